/* The interpreter behind pythonfmu's library (see embedded_python.h).
 *
 * libpython is reached only through dlsym, never linked by name, so that one binary
 * can use the host's interpreter or load a runtime by path (the one bundled in a
 * standalone FMU) and can tell a missing runtime through the host's logger. Python.h
 * is included for the types and signatures only.
 *
 * The interpreter started here is configured through PyConfig alone: isolated, UTF-8,
 * no site, no signal handlers, no locale change, no bytecode written. The process
 * environment is neither read for Python's variables (PYTHONHOME, PYTHONPATH ...) nor
 * changed.
 */
#define _GNU_SOURCE
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <dlfcn.h>
#include <link.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "embedded_python.h"
#include "unpack.h"

#define PYTHON_FUNCTIONS(X) \
    X(Py_IsInitialized) X(Py_GetVersion) X(PyPreConfig_InitIsolatedConfig) \
    X(Py_PreInitialize) X(PyConfig_InitIsolatedConfig) X(PyConfig_SetBytesString) \
    X(PyWideStringList_Append) X(Py_InitializeFromConfig) X(PyConfig_Clear) \
    X(PyStatus_Exception) X(Py_DecodeLocale) X(PyMem_RawFree) X(PyEval_SaveThread) \
    X(PyEval_RestoreThread) X(PyGILState_GetThisThreadState) X(PyGILState_Ensure) \
    X(PyThreadState_Clear) X(PyThreadState_DeleteCurrent) X(PyImport_ImportModule) \
    X(Py_DecRef) X(PyErr_Clear)

#define DECLARE_POINTER(name) __typeof__(&name) name;
static struct {
    PYTHON_FUNCTIONS(DECLARE_POINTER)
} py;
#undef DECLARE_POINTER

static pthread_mutex_t start_lock = PTHREAD_MUTEX_INITIALIZER;
static int started;            /* 1 once an interpreter is available */
static int start_failed;       /* 1 when a failed start left a half-initialised runtime */
static char start_error[1024]; /* the outcome told to every later caller */
static char origin[1200];

/* A runtime in a link-map namespace of its own (beside a host Python of another
 * version): its own copy of libc, whose per-thread locale tables must be set up on each
 * host thread before it runs code there. */
static Lmid_t guest = LM_ID_BASE;
static int isolate;            /* start the runtime in its own namespace */
static char host_version[64];  /* of the host's Python, when isolated */
static void (*guest_ctype_init)(void);

/* The thread states created here, one per host thread, released when the thread ends. */
static pthread_key_t state_key;
static __thread int thread_attached;

static void release_state(PyThreadState *state)
{
    py.PyEval_RestoreThread(state);
    py.PyThreadState_Clear(state);
    py.PyThreadState_DeleteCurrent();  /* also releases the GIL */
}

static void release_state_at_thread_end(void *state)
{
    /* After the host finalised its interpreter, the state is gone already. */
    if (state && py.Py_IsInitialized())
        release_state(state);
}

int embedded_python_symbol(void *library, const char *where, const char *name,
                           void **pointer, char *error, size_t size)
{
    if ((*pointer = dlsym(library, name)))
        return 0;
    snprintf(error, size, "%s has no %s", where, name);
    return -1;
}

static int resolve(void *library, const char *where, char *error, size_t size)
{
#define RESOLVE(name) \
    if (embedded_python_symbol(library, where, #name, (void **)&py.name, error, size)) \
        return -1;
    PYTHON_FUNCTIONS(RESOLVE)
#undef RESOLVE
    return 0;
}

static int is_file(const char *path)
{
    struct stat s;
    return !stat(path, &s) && S_ISREG(s.st_mode);
}

static int is_directory(const char *path)
{
    struct stat s;
    return !stat(path, &s) && S_ISDIR(s.st_mode);
}

/* Appends the ':'-separated absolute entries of `list` to the module search path. */
static PyStatus append_list(PyConfig *config, const char *list)
{
    PyStatus status = {0};
    const char *p = list;
    while (p && *p) {
        const char *end = strchr(p, ':');
        size_t n = end ? (size_t)(end - p) : strlen(p);
        if (n) {
            char entry[PATH_MAX];
            snprintf(entry, sizeof entry, "%.*s", (int)n, p);
            wchar_t *wide = py.Py_DecodeLocale(entry, NULL);
            if (!wide)
                return (PyStatus){._type = 1, .func = "append_list",
                                  .err_msg = "a module search path entry is not UTF-8"};
            status = py.PyWideStringList_Append(&config->module_search_paths, wide);
            py.PyMem_RawFree(wide);
            if (py.PyStatus_Exception(status))
                return status;
        }
        p = end ? end + 1 : NULL;
    }
    return status;
}

static PyStatus configure(PyConfig *config, const embedded_python_setup *setup)
{
    PyStatus status = py.PyConfig_SetBytesString(config, &config->home, setup->home);
    if (py.PyStatus_Exception(status))
        return status;
    config->site_import = 0;
    config->install_signal_handlers = 0;
    config->write_bytecode = 0;  /* never write into the FMU's or the builder's folders */
    config->module_search_paths_set = 1;
    if (py.PyStatus_Exception(status = append_list(config, setup->first_paths)))
        return status;
    for (size_t k = 0; k < setup->n_home_paths; k++) {
        char entry[PATH_MAX];
        snprintf(entry, sizeof entry, "%s/%s", setup->home, setup->home_paths[k]);
        if (py.PyStatus_Exception(status = append_list(config, entry)))
            return status;
    }
    return append_list(config, setup->extra_paths);
}

/* The libpython of this name that an FMU of this process already loaded into a
 * namespace of its own, or NULL. */
static void *find_isolated(const char *library)
{
    const char *name = strrchr(library, '/') ? strrchr(library, '/') + 1 : library;
    void *handle = NULL;
    for (Lmid_t id = 1; id < 16 && !handle; id++)
        handle = dlmopen(id, name, RTLD_NOW | RTLD_NOLOAD);
    return handle;
}

/* The runtime's namespace: the one where an FMU of this process already loaded a
 * libpython of this name, or a new one. In a new namespace, thread-specific keys are
 * reserved in its libc up to beyond the host's: both libcs number their keys from 0
 * in the same per-thread table. */
static void *load_isolated(const char *library, char *error, size_t size)
{
    void *handle = find_isolated(library);
    const int found = handle != NULL;
    if (!found)
        handle = dlmopen(LM_ID_NEWLM, library, RTLD_NOW);
    if (!handle) {
        snprintf(error, size, "cannot load the Python runtime in a namespace of its own: %s",
                 dlerror());
        return NULL;
    }
    void *libc = NULL;
    if (dlinfo(handle, RTLD_DI_LMID, &guest)
        || !(libc = dlmopen(guest, "libc.so.6", RTLD_NOW | RTLD_NOLOAD))
        || !(*(void **)&guest_ctype_init = dlsym(libc, "__ctype_init"))) {
        snprintf(error, size, "the C library of the Python runtime's namespace is not usable");
        return NULL;
    }
    guest_ctype_init();
    if (found)
        return handle;
    int (*guest_key_create)(pthread_key_t *, void (*)(void *)) =
        dlsym(libc, "pthread_key_create");
    pthread_key_t host_next, guest_key;
    if (!guest_key_create || pthread_key_create(&host_next, NULL)) {
        snprintf(error, size, "no thread-specific key is left");
        return NULL;
    }
    pthread_key_delete(host_next);
    /* Keys from 32 on live in blocks that each libc frees on its own at thread end; the
     * host may create keys later, up to the reserved ones. */
    const pthread_key_t reserve = host_next + 4 > 20 ? host_next + 4 : 20;
    if (reserve + 8 > 32) {
        snprintf(error, size, "the host uses too many thread-specific keys (%u) to run the "
                              "Python runtime beside its own", (unsigned)host_next);
        return NULL;
    }
    do {
        if (guest_key_create(&guest_key, NULL)) {
            snprintf(error, size, "no thread-specific key is left in the runtime's namespace");
            return NULL;
        }
    } while (guest_key < reserve);
    return handle;
}

void *embedded_python_load(const char *path, int flags)
{
    return guest == LM_ID_BASE ? dlopen(path, flags) : dlmopen(guest, path, flags);
}

/* Imports the modules listed in the runtime, so that FMUs sharing this interpreter
 * never need the runtime's files again: a host may delete the unzipped FMU that
 * started it (fmpy's simulate_fmu does) while others go on. A module that fails to
 * import is left to fail where it is used. */
static void preload(const embedded_python_setup *setup)
{
    if (!setup->preload[0])
        return;
    char path[PATH_MAX], name[512];
    snprintf(path, sizeof path, "%s/%s", setup->home, setup->preload);
    FILE *list = fopen(path, "r");
    if (!list)
        return;
    while (fgets(name, sizeof name, list)) {
        name[strcspn(name, "\r\n")] = '\0';
        PyObject *module = name[0] ? py.PyImport_ImportModule(name) : NULL;
        if (module)
            py.Py_DecRef(module);
        else
            py.PyErr_Clear();
    }
    fclose(list);
}

static void tell_shared_isolated(void)
{
    snprintf(origin, sizeof origin, "the Python %.*s another FMU started in a link-map "
                                    "namespace of its own (the host runs Python %s)",
             (int)strcspn(py.Py_GetVersion(), " "), py.Py_GetVersion(), host_version);
}

/* Sets *shared when another FMU of this process (of either FMI standard) started the
 * runtime in a namespace of its own: this FMU runs on it, and its own runtime is
 * neither unpacked nor read. */
static int share_isolated(const embedded_python_setup *setup, int *shared, char *error,
                          size_t size)
{
    *shared = 0;
    if (!isolate || !find_isolated(setup->library))
        return 0;
    void *library = load_isolated(setup->library, error, size);
    if (!library || resolve(library, setup->library, error, size))
        return -1;
    if (!py.Py_IsInitialized())  /* loaded there but not started: started below */
        return 0;
    tell_shared_isolated();
    *shared = 1;
    return 0;
}

static int start_here(const embedded_python_setup *setup, char *error, size_t size)
{
    int shared;
    if (share_isolated(setup, &shared, error, size))
        return -1;
    if (shared)
        return 0;
    char probe[PATH_MAX];
    snprintf(probe, sizeof probe, "%s/%s", setup->home, setup->stdlib_probe);
    /* Unpacked only here, where it is needed: a host whose own Python runs the FMU
     * never pays for inflating the runtime. */
    const int unpack = setup->packed[0] && !is_directory(setup->home)
                       && is_file(setup->packed);
    if (unpack && unpack_archive(setup->packed, setup->home, error, size))
        return -1;
    if (!is_directory(setup->home)) {
        snprintf(error, size, "the Python home '%s' is not a folder", setup->home);
        return -1;
    }
    if (!is_file(probe)) {
        snprintf(error, size, "the Python home '%s' holds no Python %s standard library "
                              "(%s/%s is missing)", setup->home, setup->version, setup->home,
                 setup->stdlib_probe);
        return -1;
    }
    void *library = isolate ? load_isolated(setup->library, error, size)
                            : dlopen(setup->library, RTLD_NOW | RTLD_GLOBAL);
    if (!library) {
        if (!isolate)
            snprintf(error, size, "cannot load the Python runtime: %s", dlerror());
        return -1;
    }
    if (resolve(library, setup->library, error, size))
        return -1;
    if (isolate && py.Py_IsInitialized()) {  /* another FMU started it there meanwhile */
        tell_shared_isolated();
        return 0;
    }

    PyPreConfig preconfig;
    py.PyPreConfig_InitIsolatedConfig(&preconfig);
    preconfig.utf8_mode = 1;  /* file names as UTF-8 whatever the host's locale */
    PyStatus status = py.Py_PreInitialize(&preconfig);
    if (!py.PyStatus_Exception(status)) {
        PyConfig config;
        py.PyConfig_InitIsolatedConfig(&config);
        status = configure(&config, setup);
        if (!py.PyStatus_Exception(status)) {
            status = py.Py_InitializeFromConfig(&config);
            start_failed = py.PyStatus_Exception(status);
        }
        py.PyConfig_Clear(&config);
    }
    if (py.PyStatus_Exception(status)) {
        snprintf(error, size, "the Python runtime at '%s' did not start: %s%s%s", setup->home,
                 status.func ? status.func : "", status.func ? ": " : "",
                 status.err_msg ? status.err_msg : "unknown error");
        return -1;
    }
    preload(setup);
    /* This thread keeps its state (it is the interpreter's main one); the GIL is
     * released until a call needs it. */
    py.PyEval_SaveThread();
    thread_attached = 1;
    snprintf(origin, sizeof origin, "Python %.*s started from %s%s%s%s%s",
             (int)strcspn(py.Py_GetVersion(), " "), py.Py_GetVersion(), setup->home,
             unpack ? " (unpacked from its archive now)" : "",
             isolate ? ", in a link-map namespace of its own (the host runs Python " : "",
             isolate ? host_version : "", isolate ? ")" : "");
    return 0;
}

/* The interpreter running in the process (the host's, or one another FMU started),
 * when there is one of the right version. */
static int use_host(const embedded_python_setup *setup, int *used, char *error, size_t size)
{
    __typeof__(&Py_IsInitialized) host_is_initialized = dlsym(RTLD_DEFAULT,
                                                              "Py_IsInitialized");
    *used = 0;
    if (!host_is_initialized || !host_is_initialized())
        return 0;
    if (resolve(RTLD_DEFAULT, "the host's Python", error, size))
        return -1;
    const char *version = py.Py_GetVersion();
    size_t n = strlen(setup->version);
    if ((strncmp(version, setup->version, n) || version[n] != '.') && setup->may_isolate) {
        snprintf(host_version, sizeof host_version, "%.*s", (int)strcspn(version, " "),
                 version);
        isolate = 1;
        return 0;
    }
    if (strncmp(version, setup->version, n) || version[n] != '.') {
        snprintf(error, size, "the host process runs Python %.*s, and this FMU's Python "
                              "model needs Python %s", (int)strcspn(version, " "), version,
                 setup->version);
        return -1;
    }
    snprintf(origin, sizeof origin, "the Python %.*s already running in this process",
             (int)strcspn(version, " "), version);
    *used = 1;
    return 0;
}

int embedded_python_start(const embedded_python_setup *setup, char *error, size_t size)
{
    pthread_mutex_lock(&start_lock);
    if (!started && !start_failed) {
        int used;
        start_error[0] = '\0';
        int failed = use_host(setup, &used, start_error, sizeof start_error);
        if (!failed && !used)
            failed = start_here(setup, start_error, sizeof start_error);
        /* One key of the host's libc: isolated, below the keys reserved for the
         * runtime's libc (see load_isolated), so that the two never share a number. */
        if (!failed && pthread_key_create(&state_key, release_state_at_thread_end)) {
            snprintf(start_error, sizeof start_error, "no thread-specific key is left");
            failed = 1;
        }
        started = !failed;
    }
    int ok = started;
    if (!ok)
        snprintf(error, size, "%s", start_error);
    pthread_mutex_unlock(&start_lock);
    return ok ? 0 : -1;
}

const char *embedded_python_origin(void) { return started ? origin : ""; }

void embedded_python_attach(void)
{
    if (thread_attached)
        return;
    if (guest_ctype_init)
        guest_ctype_init();
    /* A host thread that runs Python code has its own state; pythonfmu uses it. */
    if (!py.PyGILState_GetThisThreadState()) {
        py.PyGILState_Ensure();
        pthread_setspecific(state_key, py.PyEval_SaveThread());
    }
    thread_attached = 1;
}

void embedded_python_detach(void)
{
    if (!thread_attached)
        return;
    PyThreadState *state = pthread_getspecific(state_key);
    if (state) {
        pthread_setspecific(state_key, NULL);
        release_state(state);
    }
    thread_attached = 0;
}

/* ------------------------------------------------------------------------------------
 * What a guard needs around the interpreter: where its FMU is, which interpreter its
 * build describes, and pythonfmu's library.
 * ---------------------------------------------------------------------------------- */

static char binary_dir[PATH_MAX];

__attribute__((constructor)) static void find_binary_dir(void)
{
    Dl_info info;
    if (dladdr((void *)&find_binary_dir, &info) && info.dli_fname
        && realpath(info.dli_fname, binary_dir)) {
        char *slash = strrchr(binary_dir, '/');
        if (slash)
            *slash = '\0';
    }
}

const char *embedded_python_binary_dir(void) { return binary_dir; }

int embedded_python_start_build(const embedded_python_build *build, char *error,
                                size_t size)
{
    char home[PATH_MAX + 64], library[PATH_MAX + 128], packed[PATH_MAX + 64] = "";
    const char *chosen = getenv("UVMS_COSIM_PYTHONHOME");
    if (chosen && *chosen)
        snprintf(home, sizeof home, "%s", chosen);
    else if (build->standalone) {
        snprintf(home, sizeof home, "%s/../../resources/%s", binary_dir, build->home);
        snprintf(packed, sizeof packed, "%s/../../resources/%s", binary_dir, build->packed);
    }
    else
        snprintf(home, sizeof home, "%s", build->home);
    if (build->standalone)
        snprintf(library, sizeof library, "%s/%s", home, build->library);
    else
        snprintf(library, sizeof library, "%s", build->library);
    const char *first = getenv("UVMS_COSIM_PYTHONPATH");
    const embedded_python_setup setup = {
        .library = library, .home = home, .stdlib_probe = build->stdlib_probe,
        .home_paths = build->home_paths, .n_home_paths = build->n_home_paths,
        .extra_paths = build->extra_paths, .first_paths = first ? first : "",
        .version = build->version, .may_isolate = build->standalone,
        .preload = build->preload, .packed = packed};
    return embedded_python_start(&setup, error, size);
}

/* pythonfmu (0.7.0, and pythonfmu3) releases its interpreter state twice at process
 * exit: once by the static destructor of its shared pointer (run by exit()), then
 * again from its library destructor (run later by the dynamic loader) on the destroyed
 * pointer, a double free that aborts the host at random. Releasing it through its own
 * finalizePythonInterpreter() in an exit handler registered after pythonfmu's statics,
 * so run before them, leaves both later releases a null pointer. */
static void (*release_python_state)(void);

static void release_python_state_at_exit(void)
{
    if (release_python_state)
        release_python_state();
}

static pthread_mutex_t forward_lock = PTHREAD_MUTEX_INITIALIZER;
static int forward_loaded;
static char forward_error[PATH_MAX + 256];

int embedded_python_load_forward(const char *file,
                                 int (*resolve)(void *library, const char *path,
                                                char *error, size_t size),
                                 char *error, size_t size)
{
    pthread_mutex_lock(&forward_lock);
    if (!forward_loaded && !forward_error[0]) {
        char path[PATH_MAX + 64];
        snprintf(path, sizeof path, "%s/%s", binary_dir, file);
        void *lib = embedded_python_load(path, RTLD_NOW | RTLD_LOCAL);
        if (!lib)
            snprintf(forward_error, sizeof forward_error, "cannot load %s: %s", path,
                     dlerror());
        else if (!resolve(lib, path, forward_error, sizeof forward_error)) {
            forward_loaded = 1;
            *(void **)&release_python_state = dlsym(lib, "finalizePythonInterpreter");
            Dl_info self;
            /* The exit handler lives in this library: keep it mapped until exit even
             * if the host unloads the FMU. */
            if (release_python_state
                && dladdr((void *)&release_python_state_at_exit, &self) && self.dli_fname
                && dlopen(self.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE))
                atexit(release_python_state_at_exit);
        }
    }
    const int loaded = forward_loaded;
    if (!loaded)
        snprintf(error, size, "%s", forward_error);
    pthread_mutex_unlock(&forward_lock);
    return loaded;
}
