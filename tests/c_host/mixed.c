/* FMI 2.0 and FMI 3.0 co-simulation FMUs side by side in one plain C process, as a
 * master that speaks both standards runs them, for testing that FMUs of the two
 * standards share the process without Python in the host.
 *
 *   mixed WIRING STEP STOP [-l]
 *
 * WIRING has one statement a line ('#' starts a comment):
 *   fmu2 NAME LIBRARY RESOURCE_URI GUID     an FMI 2.0 instance
 *   fmu3 NAME LIBRARY RESOURCE_PATH TOKEN   an FMI 3.0 instance (at most 8 in all)
 *   set NAME VR VALUE...                    Real or Float64 values set in
 *                                           initialization mode
 *   connect FROM VR TO VR N                 N values of an output of FROM to an input
 *                                           of TO
 *   record NAME VR N                        N values printed at every communication
 *                                           point
 * N values at VR are, in an FMI 3.0 FMU, those of the variable VR (an array: all its
 * values); in an FMI 2.0 FMU, the Reals VR, VR + 1, ... VR + N - 1 (the elements of a
 * vector, declared one after another), so that a connection may join the two.
 * The instances are instantiated in the order of the wiring (-l: with loggingOn), and
 * each enters initialization mode with start time 0 and stop time STOP. At each
 * communication point the connections are applied in their order, the recorded values
 * are printed as a CSV row after the time, and every instance steps. Exits with 0,
 * with 2 on a bad wiring, or with 1 after an FMI call that does not return OK (the
 * call and the instance named on stderr).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_abi.h"
#include "fmi3Functions.h"
#include "host_logger.h"

#define MAX_FMUS 8
#define MAX_LINKS 256
#define MAX_VALUES 64

#define FMI2_FUNCTIONS(X) \
    X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment) \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2SetReal) \
    X(fmi2GetReal) X(fmi2DoStep) X(fmi2Terminate)

#define FMI3_FUNCTIONS(X) \
    X(fmi3InstantiateCoSimulation) X(fmi3FreeInstance) X(fmi3EnterInitializationMode) \
    X(fmi3ExitInitializationMode) X(fmi3SetFloat64) X(fmi3GetFloat64) X(fmi3DoStep) \
    X(fmi3Terminate)

typedef struct {
    char name[64];
    int version;            /* 2 or 3: which of the two sets below is in use */
    fmi2Component c;
    fmi3Instance instance;
#define DECLARE2(function) __typeof__(&function) function;
#define DECLARE3(function) function##TYPE *function;
    FMI2_FUNCTIONS(DECLARE2)
    FMI3_FUNCTIONS(DECLARE3)
#undef DECLARE2
#undef DECLARE3
} fmu_t;

typedef struct {
    int from, to;           /* instances; for set and record only `to` */
    unsigned from_vr, to_vr;
    size_t n;               /* values: 1 for a scalar, the size of an FMI 3.0 array */
    double values[MAX_VALUES];  /* those of a set */
} link_t;

static fmu_t fmus[MAX_FMUS];
static int n_fmus;
static link_t sets[MAX_LINKS], connections[MAX_LINKS], records[MAX_LINKS];
static int n_sets, n_connections, n_records;
static int logging_on;

/* 0 when `status` (fmi2Status or fmi3Status: the same numbers) is OK; otherwise says
 * which call of which instance returned what, and 1. */
static int check(const fmu_t *f, const char *function, int status)
{
    if (!status)
        return 0;
    fprintf(stderr, "mixed: %s of %s returned %s\n", function, f->name, STATUS[status]);
    return 1;
}

#define CHECK(call) \
    do { \
        if (call) \
            return 1; \
    } while (0)

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                    fmi3String message)
{
    fprintf(stderr, "[%s] %s (%s): %s\n", STATUS[status], ((const fmu_t *)env)->name,
            category ? category : "", message ? message : "");
}

static void bad_wiring(const char *why, const char *line)
{
    fprintf(stderr, "mixed: %s in the wiring line '%s'\n", why, line);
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

static void *open_library(const char *library)
{
    void *handle = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (!handle)
        fprintf(stderr, "mixed: %s\n", dlerror());
    return handle;
}

#define RESOLVE(function) \
    if (!(*(void **)&f->function = dlsym(handle, #function))) { \
        fprintf(stderr, "mixed: %s\n", dlerror()); \
        return 0; \
    }

static int load2(fmu_t *f, const char *library, const char *resources, const char *guid)
{
    void *handle = open_library(library);
    if (!handle)
        return 0;
    FMI2_FUNCTIONS(RESOLVE)
    static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    f->c = f->fmi2Instantiate(f->name, fmi2CoSimulation, guid, resources, &callbacks,
                              fmi2False, logging_on);
    if (!f->c)
        fprintf(stderr, "mixed: fmi2Instantiate of %s returned NULL\n", f->name);
    return f->c != NULL;
}

static int load3(fmu_t *f, const char *library, const char *resources, const char *token)
{
    void *handle = open_library(library);
    if (!handle)
        return 0;
    FMI3_FUNCTIONS(RESOLVE)
    f->instance = f->fmi3InstantiateCoSimulation(f->name, token, resources, fmi3False,
                                                 logging_on, fmi3False, fmi3False, NULL, 0,
                                                 f, logger3, NULL);
    if (!f->instance)
        fprintf(stderr, "mixed: fmi3InstantiateCoSimulation of %s returned NULL\n", f->name);
    return f->instance != NULL;
}
#undef RESOLVE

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
        fprintf(stderr, "mixed: cannot open %s\n", path);
        exit(2);
    }
    char line[4096], a[1024], b[1024], c[1024], d[1024];
    unsigned version, v1, v2, n;
    int used;
    while (fgets(line, sizeof line, file)) {
        char *hash = strchr(line, '#');
        if (hash)
            *hash = '\0';
        line[strcspn(line, "\r\n")] = '\0';
        if (sscanf(line, " fmu%u %63s %1023s %1023s %1023s", &version, a, b, c, d) == 5) {
            if (version != 2 && version != 3)
                bad_wiring("an fmu is fmu2 or fmu3", line);
            if (n_fmus == MAX_FMUS)
                bad_wiring("more than 8 fmus", line);
            fmu_t *f = &fmus[n_fmus++];
            memcpy(f->name, a, strlen(a) + 1);  /* %63s: it fits */
            f->version = (int)version;
            if (!(version == 2 ? load2(f, b, c, d) : load3(f, b, c, d)))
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

/* The calls of the two standards that the run makes, each returning 0 or 1 (see
 * check). */

/* The FMI 2.0 value references of `n` values at `vr`: vr, vr + 1, ... */
static const fmi2ValueReference *consecutive(unsigned vr, size_t n)
{
    static fmi2ValueReference refs[MAX_VALUES];
    for (size_t e = 0; e < n; e++)
        refs[e] = vr + (fmi2ValueReference)e;
    return refs;
}

static int get(const fmu_t *f, unsigned vr, size_t n, double *values)
{
    if (f->version == 2)
        return check(f, "fmi2GetReal", f->fmi2GetReal(f->c, consecutive(vr, n), n, values));
    const fmi3ValueReference ref = vr;
    return check(f, "fmi3GetFloat64", f->fmi3GetFloat64(f->instance, &ref, 1, values, n));
}

static int set(const fmu_t *f, unsigned vr, size_t n, const double *values)
{
    if (f->version == 2)
        return check(f, "fmi2SetReal", f->fmi2SetReal(f->c, consecutive(vr, n), n, values));
    const fmi3ValueReference ref = vr;
    return check(f, "fmi3SetFloat64", f->fmi3SetFloat64(f->instance, &ref, 1, values, n));
}

static int enter_initialization(const fmu_t *f, double stop)
{
    if (f->version == 2) {
        CHECK(check(f, "fmi2SetupExperiment",
                    f->fmi2SetupExperiment(f->c, fmi2False, 0.0, 0.0, fmi2True, stop)));
        return check(f, "fmi2EnterInitializationMode", f->fmi2EnterInitializationMode(f->c));
    }
    return check(f, "fmi3EnterInitializationMode",
                 f->fmi3EnterInitializationMode(f->instance, fmi3False, 0.0, 0.0, fmi3True,
                                                stop));
}

static int exit_initialization(const fmu_t *f)
{
    if (f->version == 2)
        return check(f, "fmi2ExitInitializationMode", f->fmi2ExitInitializationMode(f->c));
    return check(f, "fmi3ExitInitializationMode", f->fmi3ExitInitializationMode(f->instance));
}

static int step(const fmu_t *f, double t, double h)
{
    if (f->version == 2)
        return check(f, "fmi2DoStep", f->fmi2DoStep(f->c, t, h, fmi2True));
    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
    fmi3Float64 last = t;
    CHECK(check(f, "fmi3DoStep", f->fmi3DoStep(f->instance, t, h, fmi3True, &event,
                                               &terminate, &early, &last)));
    if (terminate || early) {
        fprintf(stderr, "mixed: fmi3DoStep of %s at %.17g: terminateSimulation %d, "
                        "earlyReturn %d\n", f->name, t, terminate, early);
        return 1;
    }
    return 0;
}

static int finish(const fmu_t *f)
{
    if (f->version == 2) {
        CHECK(check(f, "fmi2Terminate", f->fmi2Terminate(f->c)));
        f->fmi2FreeInstance(f->c);
        return 0;
    }
    CHECK(check(f, "fmi3Terminate", f->fmi3Terminate(f->instance)));
    f->fmi3FreeInstance(f->instance);
    return 0;
}

static int exchange(double t)
{
    double values[MAX_VALUES];
    for (int k = 0; k < n_connections; k++) {
        const link_t *l = &connections[k];
        CHECK(get(&fmus[l->from], l->from_vr, l->n, values));
        CHECK(set(&fmus[l->to], l->to_vr, l->n, values));
    }
    printf("%.17g", t);
    for (int k = 0; k < n_records; k++) {
        const link_t *r = &records[k];
        CHECK(get(&fmus[r->to], r->to_vr, r->n, values));
        for (size_t e = 0; e < r->n; e++)
            printf(",%.17g", values[e]);
    }
    putchar('\n');
    return 0;
}

int main(int argc, char **argv)
{
    if ((argc != 4 && argc != 5) || (argc == 5 && strcmp(argv[4], "-l"))) {
        fprintf(stderr, "usage: mixed WIRING STEP STOP [-l]\n");
        return 2;
    }
    logging_on = argc == 5;
    read_wiring(argv[1]);
    const double h = atof(argv[2]), stop = atof(argv[3]);
    const long n_steps = lround(stop / h);
    for (int k = 0; k < n_fmus; k++)
        CHECK(enter_initialization(&fmus[k], stop));
    for (int k = 0; k < n_sets; k++)
        CHECK(set(&fmus[sets[k].to], sets[k].to_vr, sets[k].n, sets[k].values));
    for (int k = 0; k < n_fmus; k++)
        CHECK(exit_initialization(&fmus[k]));
    for (long s = 0; s < n_steps; s++) {
        const double t = (double)s * h;
        CHECK(exchange(t));
        for (int k = 0; k < n_fmus; k++)
            CHECK(step(&fmus[k], t, h));
    }
    CHECK(exchange((double)n_steps * h));
    for (int k = 0; k < n_fmus; k++)
        CHECK(finish(&fmus[k]));
    return 0;
}
