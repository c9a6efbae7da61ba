/* A closed loop of several FMI 3.0 co-simulation FMUs in one plain C process, for
 * testing FMUs that run together without Python in the host.
 *
 *   loop3 WIRING STEP STOP
 *
 * WIRING has one statement a line ('#' starts a comment):
 *   fmu NAME LIBRARY RESOURCE_PATH TOKEN   an instance (at most 8)
 *   set NAME VR VALUE...                   a Float64 set in initialization mode (an
 *                                          array: all its values)
 *   connect FROM VR TO VR N                a Float64 output of FROM (N values: an array
 *                                          is one value reference) to an input of TO
 *   record NAME VR N                       a Float64 (its N values) printed at every
 *                                          communication point
 * Every instance enters initialization mode with start time 0 and stop time STOP. At
 * each communication point the connections are applied in their order (each reads its
 * source's output then, so a later connection sees the inputs set by an earlier one),
 * the recorded values are printed as a CSV row after the time, and every instance
 * steps. Exits with 0, with 2 on a bad wiring, or with 1 after an FMI call that does
 * not return fmi3OK (the call and the instance named on stderr).
 */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define MAX_FMUS 8
#define MAX_LINKS 256
#define MAX_VALUES 64

static const char *const STATUS[] = {"OK", "Warning", "Discard", "Error", "Fatal"};

#define FUNCTIONS(X) \
    X(fmi3InstantiateCoSimulation) X(fmi3FreeInstance) X(fmi3EnterInitializationMode) \
    X(fmi3ExitInitializationMode) X(fmi3SetFloat64) X(fmi3GetFloat64) X(fmi3DoStep) \
    X(fmi3Terminate)

typedef struct {
    char name[64];
    fmi3Instance instance;
#define DECLARE(function) function##TYPE *function;
    FUNCTIONS(DECLARE)
#undef DECLARE
} fmu_t;

typedef struct {
    int from, to;  /* instances; for set and record only `to` */
    fmi3ValueReference from_vr, to_vr;
    size_t n;      /* values: 1 for a scalar, the size of an array */
    double values[MAX_VALUES];  /* those of a set */
} link_t;

static fmu_t fmus[MAX_FMUS];
static int n_fmus;
static link_t sets[MAX_LINKS], connections[MAX_LINKS], records[MAX_LINKS];
static int n_sets, n_connections, n_records;

/* Calls `function` of FMU `f` on its instance; returns 1 from the caller unless fmi3OK. */
#define CALL(f, function, ...) \
    do { \
        const fmi3Status status_ = (f)->function((f)->instance, ##__VA_ARGS__); \
        if (status_ != fmi3OK) { \
            fprintf(stderr, "loop3: %s of %s returned %s\n", #function, (f)->name, \
                    STATUS[status_]); \
            return 1; \
        } \
    } while (0)

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message)
{
    fprintf(stderr, "[%s] %s (%s): %s\n", STATUS[status], ((const fmu_t *)env)->name,
            category ? category : "", message ? message : "");
}

static void bad_wiring(const char *why, const char *line)
{
    fprintf(stderr, "loop3: %s in the wiring line '%s'\n", why, line);
    exit(2);
}

static int find(const char *name, const char *line)
{
    for (int k = 0; k < n_fmus; k++)
        if (!strcmp(fmus[k].name, name))
            return k;
    bad_wiring("no fmu of that name", line);
    return -1;
}

static size_t count(unsigned n, const char *line)
{
    if (n < 1 || n > MAX_VALUES)
        bad_wiring("a value count out of 1..64", line);
    return n;
}

static int load(fmu_t *f, const char *library, const char *resources, const char *token)
{
    void *handle = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (!handle) {
        fprintf(stderr, "loop3: %s\n", dlerror());
        return 0;
    }
#define RESOLVE(function) \
    if (!(*(void **)&f->function = dlsym(handle, #function))) { \
        fprintf(stderr, "loop3: %s\n", dlerror()); \
        return 0; \
    }
    FUNCTIONS(RESOLVE)
#undef RESOLVE
    f->instance = f->fmi3InstantiateCoSimulation(f->name, token, resources, fmi3False,
                                                 fmi3False, fmi3False, fmi3False, NULL, 0,
                                                 f, logger, NULL);
    if (!f->instance)
        fprintf(stderr, "loop3: fmi3InstantiateCoSimulation of %s returned NULL\n", f->name);
    return f->instance != NULL;
}

/* The values after the value reference of a set line, which `rest` starts with. */
static size_t read_values(const char *rest, double *values, const char *line)
{
    size_t n = 0;
    char *end;
    for (double v = strtod(rest, &end); end != rest; v = strtod(rest, &end)) {
        if (n == MAX_VALUES)
            bad_wiring("more than 64 values", line);
        values[n++] = v;
        rest = end;
    }
    if (!n || strspn(rest, " \t\r\n") != strlen(rest))
        bad_wiring("a set needs numbers", line);
    return n;
}

static void read_wiring(const char *path)
{
    FILE *file = fopen(path, "r");
    if (!file) {
        fprintf(stderr, "loop3: cannot open %s\n", path);
        exit(2);
    }
    char line[4096], a[1024], b[1024], c[1024], d[1024];
    unsigned v1, v2, n;
    int used;
    while (fgets(line, sizeof line, file)) {
        char *hash = strchr(line, '#');
        if (hash)
            *hash = '\0';
        line[strcspn(line, "\r\n")] = '\0';
        if (sscanf(line, " fmu %63s %1023s %1023s %1023s", a, b, c, d) == 4) {
            if (n_fmus == MAX_FMUS)
                bad_wiring("more than 8 fmus", line);
            fmu_t *f = &fmus[n_fmus++];
            memcpy(f->name, a, strlen(a) + 1);  /* %63s: it fits */
            if (!load(f, b, c, d))
                exit(1);
        } else if (sscanf(line, " set %1023s %u%n", a, &v1, &used) == 2) {
            if (n_sets == MAX_LINKS)
                bad_wiring("more than 256 sets", line);
            link_t *s = &sets[n_sets++];
            *s = (link_t){0, find(a, line), 0, v1, 0, {0.0}};
            s->n = read_values(line + used, s->values, line);
        } else if (sscanf(line, " connect %1023s %u %1023s %u %u", a, &v1, b, &v2, &n) == 5) {
            if (n_connections == MAX_LINKS)
                bad_wiring("more than 256 connections", line);
            connections[n_connections++] = (link_t){find(a, line), find(b, line), v1, v2,
                                                    count(n, line), {0.0}};
        } else if (sscanf(line, " record %1023s %u %u", a, &v1, &n) == 3) {
            if (n_records == MAX_LINKS)
                bad_wiring("more than 256 records", line);
            records[n_records++] = (link_t){0, find(a, line), 0, v1, count(n, line), {0.0}};
        } else if (strspn(line, " \t") != strlen(line)) {
            bad_wiring("no statement", line);
        }
    }
    fclose(file);
}

static int exchange(double t)
{
    double values[MAX_VALUES];
    for (int k = 0; k < n_connections; k++) {
        const link_t *l = &connections[k];
        CALL(&fmus[l->from], fmi3GetFloat64, &l->from_vr, 1, values, l->n);
        CALL(&fmus[l->to], fmi3SetFloat64, &l->to_vr, 1, values, l->n);
    }
    printf("%.17g", t);
    for (int k = 0; k < n_records; k++) {
        const link_t *r = &records[k];
        CALL(&fmus[r->to], fmi3GetFloat64, &r->to_vr, 1, values, r->n);
        for (size_t e = 0; e < r->n; e++)
            printf(",%.17g", values[e]);
    }
    putchar('\n');
    return 0;
}

static int step(fmu_t *f, double t, double h)
{
    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
    fmi3Float64 last = t;
    CALL(f, fmi3DoStep, t, h, fmi3True, &event, &terminate, &early, &last);
    if (terminate || early) {
        fprintf(stderr, "loop3: fmi3DoStep of %s at %.17g: terminateSimulation %d, "
                        "earlyReturn %d\n", f->name, t, terminate, early);
        return 1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: loop3 WIRING STEP STOP\n");
        return 2;
    }
    read_wiring(argv[1]);
    const double h = atof(argv[2]), stop = atof(argv[3]);
    const long n_steps = lround(stop / h);
    for (int k = 0; k < n_fmus; k++)
        CALL(&fmus[k], fmi3EnterInitializationMode, fmi3False, 0.0, 0.0, fmi3True, stop);
    for (int k = 0; k < n_sets; k++)
        CALL(&fmus[sets[k].to], fmi3SetFloat64, &sets[k].to_vr, 1, sets[k].values,
             sets[k].n);
    for (int k = 0; k < n_fmus; k++)
        CALL(&fmus[k], fmi3ExitInitializationMode);
    for (long s = 0; s < n_steps; s++) {
        const double t = (double)s * h;
        if (exchange(t))
            return 1;
        for (int k = 0; k < n_fmus; k++)
            if (step(&fmus[k], t, h))
                return 1;
    }
    if (exchange((double)n_steps * h))
        return 1;
    for (int k = 0; k < n_fmus; k++) {
        CALL(&fmus[k], fmi3Terminate);
        fmus[k].fmi3FreeInstance(fmus[k].instance);
    }
    return 0;
}
