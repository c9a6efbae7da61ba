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
