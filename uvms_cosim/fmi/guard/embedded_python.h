/* The interpreter behind pythonfmu's library: the host's when it runs one, otherwise
 * one started here from an explicit configuration, and a Python thread state for each
 * host thread that calls in. */
#ifndef UVMS_EMBEDDED_PYTHON_H
#define UVMS_EMBEDDED_PYTHON_H

#include <stddef.h>

typedef struct {
    const char *library;      /* libpython to load when the host runs no interpreter */
    const char *home;         /* sys.prefix of the interpreter started here */
    const char *stdlib_probe; /* relative to home: a file only a complete runtime has */
    const char *const *home_paths; /* module search path entries relative to home */
    size_t n_home_paths;
    const char *extra_paths;  /* absolute entries after them, ':'-separated, or "" */
    const char *first_paths;  /* absolute entries before them, ':'-separated, or "" */
    const char *version;      /* "3.11": the Python this FMU's binary was built for */
    int may_isolate;          /* beside a host Python of another version, load the
                                 runtime into a link-map namespace of its own */
    const char *preload;      /* relative to home: modules to import at start, one a
                                 line, or "" */
    const char *packed;       /* an archive of home, unpacked into it when home does not
                                 exist and an interpreter is started here, or "" */
} embedded_python_setup;

/* The interpreter a guard was built for, as its generated header says (the GUARD_*
 * defines of guard/build.py's python_defines). */
typedef struct {
    const char *home;         /* absolute, or relative to the FMU's resources folder
                                 when standalone */
    const char *library;      /* absolute, or relative to home when standalone */
    const char *stdlib_probe;
    const char *const *home_paths;
    size_t n_home_paths;
    const char *extra_paths;
    const char *version;
    int standalone;           /* the runtime is the FMU's own, under resources/ */
    const char *preload;
    const char *packed;       /* relative to the resources folder, or "" */
} embedded_python_build;

/* The embedded_python_build of the generated header, for a guard that includes it. */
#define EMBEDDED_PYTHON_BUILD(home_paths) { \
    GUARD_PYTHONHOME, GUARD_LIBPYTHON_PATH, GUARD_STDLIB_PROBE, home_paths, \
    sizeof home_paths / sizeof *home_paths, GUARD_PYTHONPATH, GUARD_PYTHON_VERSION, \
    GUARD_STANDALONE, GUARD_PRELOAD, GUARD_PACKED}

/* The folder of the library this file is compiled into (the FMU's binaries/<platform>
 * folder), or "" when it cannot be found. */
const char *embedded_python_binary_dir(void);

/* embedded_python_start for what `build` describes: its home, or UVMS_COSIM_PYTHONHOME
 * when set; UVMS_COSIM_PYTHONPATH searched first; a standalone runtime found beside
 * this binary (binaries/<platform>/../../resources/), in a namespace of its own beside
 * a host Python of another version. */
int embedded_python_start_build(const embedded_python_build *build, char *error,
                                size_t size);

/* Loads pythonfmu's library `file` from this binary's folder, once, into the runtime's
 * namespace, and calls `resolve` on it once (it looks up the functions the guard
 * forwards to: returns 0, or -1 with one line in `error`). Never unloaded: unloading
 * it makes pythonfmu finalize the interpreter it started, and numpy cannot be imported
 * again into a re-initialised one. Returns 1, or 0 with one line in `error` (the same
 * at every later call). */
int embedded_python_load_forward(const char *file,
                                 int (*resolve)(void *library, const char *path,
                                                char *error, size_t size),
                                 char *error, size_t size);

/* dlsym of `name` in `library` into *pointer: 0, or -1 with "<where> has no <name>" in
 * `error`. */
int embedded_python_symbol(void *library, const char *where, const char *name,
                           void **pointer, char *error, size_t size);

/* Makes an interpreter available to this process, once; later calls return the first
 * outcome. Returns 0, or -1 with one line in `error` naming what was tried. Never
 * aborts the process: the runtime is checked before it starts, and its start-up
 * status is read instead of letting Python exit. */
int embedded_python_start(const embedded_python_setup *setup, char *error, size_t size);

/* How the interpreter came to be, for the log: "the Python 3.11.7 already running in
 * this process" (the host's, or one another FMU started) or "Python 3.11.7 started
 * from <home>". Empty before a successful start. */
const char *embedded_python_origin(void);

/* dlopen, or dlmopen into the runtime's own namespace when it has one. */
void *embedded_python_load(const char *path, int flags);

/* Called before any call into pythonfmu's library: gives the calling thread a Python
 * thread state that outlives the call (pythonfmu's own would be created and destroyed
 * around every call), without holding the GIL between calls. */
void embedded_python_attach(void);

/* Releases the calling thread's thread state if it was created here (a thread's own
 * state goes when it ends). */
void embedded_python_detach(void);

#endif
