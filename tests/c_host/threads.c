/* An FMI 2.0 co-simulation host in plain C that calls FMUs from several threads, for
 * testing the FMUs' Python thread states and measuring the cost of a call.
 *
 *   threads LIBRARY RESOURCE_URI GUID MODE COUNT STEP STOP OUT_VR[,OUT_VR...] [VR=VALUE...]
 *
 * Every instance sets the Real settings VR=VALUE in initialization mode, then steps by
 * STEP from 0 to STOP and records the Real outputs OUT_VR after every step.
 *   hop       one instance; each step runs on a new thread, started after the previous
 *             one has ended (one instance called from many threads, never at once).
 *   parallel  COUNT instances, each stepped on its own thread, all at the same time.
 *   bench     one instance on this thread; prints "per-step-us X", the mean wall time
 *             of one set+doStep+getReal (the set writes the first setting again).
 * hop and parallel print each instance's rows as "time,out..." CSV after a line
 * "instance K", and at the end "thread-states N": the Python thread states that exist
 * once every thread has ended and every instance is freed. hop also prints
 * "thread-states-between-calls N", counted while the thread of the first step is
 * still alive after its call, and "thread-states-after-thread-end N" once it ended. Exits with 0, or 1 after an
 * FMI call that does not return fmi2OK.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2_abi.h"
#include "host_logger.h"

#define MAX_VALUES 64
#define MAX_INSTANCES 16


#define FUNCTIONS(X) \
    X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment) \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2SetReal) \
    X(fmi2GetReal) X(fmi2DoStep) X(fmi2Terminate)
#define DECLARE(name) static __typeof__(&name) p_##name;
FUNCTIONS(DECLARE)
#undef DECLARE

static fmi2ValueReference setting_vr[MAX_VALUES], output_vr[MAX_VALUES];
static double setting_value[MAX_VALUES];
static size_t n_settings, n_outputs;
static double step, stop;
static long n_steps;

typedef struct {
    fmi2Component c;
    long k;              /* steps done */
    double *rows;        /* (n_steps + 1) x n_outputs */
    int failed;
} run_t;

static int check(run_t *r, fmi2Status status, const char *what)
{
    if (status != fmi2OK) {
        fprintf(stderr, "threads: %s returned %s\n", what, STATUS[status]);
        r->failed = 1;
    }
    return status == fmi2OK;
}

static int record(run_t *r)
{
    return !n_outputs || check(r, p_fmi2GetReal(r->c, output_vr, n_outputs,
                                                r->rows + r->k * (long)n_outputs),
                               "fmi2GetReal");
}

static int one_step(run_t *r)
{
    if (!check(r, p_fmi2DoStep(r->c, (double)r->k * step, step, fmi2True), "fmi2DoStep"))
        return 0;
    r->k++;
    return record(r);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static int start(run_t *r, const char *name, const char *guid, const char *resources)
{
    r->rows = calloc((size_t)(n_steps + 1) * (n_outputs ? n_outputs : 1), sizeof(double));
    r->c = p_fmi2Instantiate(name, fmi2CoSimulation, guid, resources, &callbacks, fmi2False,
                             fmi2False);
    if (!r->c) {
        fprintf(stderr, "threads: fmi2Instantiate returned NULL\n");
        return 0;
    }
    return check(r, p_fmi2SetupExperiment(r->c, fmi2False, 0.0, 0.0, fmi2True, stop),
                 "fmi2SetupExperiment")
           && check(r, p_fmi2EnterInitializationMode(r->c), "fmi2EnterInitializationMode")
           && (!n_settings || check(r, p_fmi2SetReal(r->c, setting_vr, n_settings,
                                                     setting_value), "fmi2SetReal"))
           && check(r, p_fmi2ExitInitializationMode(r->c), "fmi2ExitInitializationMode")
           && record(r);
}

static void finish(run_t *r)
{
    check(r, p_fmi2Terminate(r->c), "fmi2Terminate");
    p_fmi2FreeInstance(r->c);
}

static pthread_barrier_t between_calls;
static int hold_thread;  /* the stepping thread waits twice on between_calls */

static void *step_once(void *arg)
{
    one_step(arg);
    if (hold_thread) {
        pthread_barrier_wait(&between_calls);
        pthread_barrier_wait(&between_calls);
    }
    return NULL;
}

static void *run_all(void *arg)
{
    run_t *r = arg;
    while (r->k < n_steps && one_step(r)) {
    }
    finish(r);
    return NULL;
}

static void print_rows(const run_t *r, int index)
{
    printf("instance %d\n", index);
    for (long k = 0; k <= r->k; k++) {
        printf("%.17g", (double)k * step);
        for (size_t j = 0; j < n_outputs; j++)
            printf(",%.17g", r->rows[k * (long)n_outputs + j]);
        putchar('\n');
    }
}

/* Python thread states of the interpreter, read through the libpython the FMU loaded
 * (global), after every other thread has ended. */
static int count_thread_states(void)
{
    void *(*main_interpreter)(void) = dlsym(RTLD_DEFAULT, "PyInterpreterState_Main");
    void *(*head)(void *) = dlsym(RTLD_DEFAULT, "PyInterpreterState_ThreadHead");
    void *(*next)(void *) = dlsym(RTLD_DEFAULT, "PyThreadState_Next");
    if (!main_interpreter || !head || !next)
        return -1;
    int n = 0;
    for (void *t = head(main_interpreter()); t; t = next(t))
        n++;
    return n;
}

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv)
{
    if (argc < 9) {
        fprintf(stderr, "usage: threads LIBRARY RESOURCE_URI GUID hop|parallel|bench COUNT "
                        "STEP STOP OUT_VR[,OUT_VR...] [VR=VALUE...]\n");
        return 2;
    }
    const char *resources = argv[2], *guid = argv[3], *mode = argv[4];
    int count = atoi(argv[5]);
    step = atof(argv[6]);
    stop = atof(argv[7]);
    n_steps = lround(stop / step);
    for (char *item = strtok(argv[8], ","); item && n_outputs < MAX_VALUES;
         item = strtok(NULL, ","))
        output_vr[n_outputs++] = (fmi2ValueReference)strtoul(item, NULL, 10);
    for (int a = 9; a < argc && n_settings < MAX_VALUES; a++) {
        if (sscanf(argv[a], "%u = %lf", &setting_vr[n_settings],
                   &setting_value[n_settings]) != 2) {
            fprintf(stderr, "threads: a setting is VR=VALUE, not '%s'\n", argv[a]);
            return 2;
        }
        n_settings++;
    }
    if (count < 1 || count > MAX_INSTANCES) {
        fprintf(stderr, "threads: COUNT must be 1 to %d\n", MAX_INSTANCES);
        return 2;
    }

    void *library = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!library) {
        fprintf(stderr, "threads: %s\n", dlerror());
        return 1;
    }
#define LOAD(name) \
    if (!(*(void **)&p_##name = dlsym(library, #name))) { \
        fprintf(stderr, "threads: %s\n", dlerror()); \
        return 1; \
    }
    FUNCTIONS(LOAD)
#undef LOAD

    run_t runs[MAX_INSTANCES] = {0};
    int failed = 0;
    if (!strcmp(mode, "bench")) {
        if (!start(&runs[0], "bench", guid, resources))
            return 1;
        const double t0 = now();
        while (runs[0].k < n_steps) {
            if ((n_settings && !check(&runs[0], p_fmi2SetReal(runs[0].c, setting_vr, 1,
                                                              setting_value), "fmi2SetReal"))
                || !one_step(&runs[0]))
                return 1;
        }
        printf("per-step-us %.3f\n", 1e6 * (now() - t0) / (double)n_steps);
        finish(&runs[0]);
        return runs[0].failed;
    }
    if (!strcmp(mode, "hop")) {
        count = 1;
        if (!start(&runs[0], "hop", guid, resources))
            return 1;
        pthread_barrier_init(&between_calls, NULL, 2);
        while (runs[0].k < n_steps && !runs[0].failed) {
            pthread_t thread;
            hold_thread = runs[0].k == 0;
            pthread_create(&thread, NULL, step_once, &runs[0]);
            if (hold_thread) {
                pthread_barrier_wait(&between_calls);
                printf("thread-states-between-calls %d\n", count_thread_states());
                pthread_barrier_wait(&between_calls);
            }
            pthread_join(thread, NULL);
            if (hold_thread)
                printf("thread-states-after-thread-end %d\n", count_thread_states());
        }
        finish(&runs[0]);
    } else if (!strcmp(mode, "parallel")) {
        pthread_t threads[MAX_INSTANCES];
        for (int i = 0; i < count; i++) {
            char name[32];
            snprintf(name, sizeof name, "parallel%d", i);
            if (!start(&runs[i], name, guid, resources))
                return 1;
        }
        for (int i = 0; i < count; i++)
            pthread_create(&threads[i], NULL, run_all, &runs[i]);
        for (int i = 0; i < count; i++)
            pthread_join(threads[i], NULL);
    } else {
        fprintf(stderr, "threads: unknown mode '%s'\n", mode);
        return 2;
    }
    for (int i = 0; i < count; i++) {
        print_rows(&runs[i], i);
        failed |= runs[i].failed;
    }
    printf("thread-states %d\n", count_thread_states());
    return failed;
}
