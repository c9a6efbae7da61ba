/* A closed loop of several FMI 2.0 co-simulation FMUs in one plain C process, for
 * testing FMUs that run together without Python in the host.
 *
 *   loop WIRING STEP STOP
 *
 * WIRING has one statement a line ('#' starts a comment):
 *   fmu NAME LIBRARY RESOURCE_URI GUID   an instance (at most 8)
 *   set NAME VR VALUE                    a Real set in initialization mode
 *   connect FROM VR TO VR                a Real output of FROM to an input of TO
 *   record NAME VR                       a Real printed at every communication point
 * At each communication point the connections are applied in their order (each reads
 * its source's output then, so a later connection sees the inputs set by an earlier
 * one), the recorded values are printed as a CSV row after "time", and every instance
 * steps. Exits with 0, or 1 after an FMI call that does not return fmi2OK.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_abi.h"
#include "host_logger.h"

#define MAX_FMUS 8
#define MAX_LINKS 256


#define FUNCTIONS(X) \
    X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment) \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2SetReal) \
    X(fmi2GetReal) X(fmi2DoStep) X(fmi2Terminate)

typedef struct {
    char name[64];
    fmi2Component c;
#define DECLARE(function) __typeof__(&function) function;
    FUNCTIONS(DECLARE)
#undef DECLARE
} fmu_t;

typedef struct {
    int from, to;  /* instances; for set and record only `to` */
    fmi2ValueReference from_vr, to_vr;
    double value;
} link_t;

static fmu_t fmus[MAX_FMUS];
static int n_fmus;
static link_t sets[MAX_LINKS], connections[MAX_LINKS], records[MAX_LINKS];
static int n_sets, n_connections, n_records;

#define CHECK(call) \
    do { \
        fmi2Status status_ = (call); \
        if (status_ != fmi2OK) { \
            fprintf(stderr, "loop: %s returned %s\n", #call, STATUS[status_]); \
            return 1; \
        } \
    } while (0)

static int find(const char *name)
{
    for (int k = 0; k < n_fmus; k++)
        if (!strcmp(fmus[k].name, name))
            return k;
    fprintf(stderr, "loop: no fmu named '%s'\n", name);
    exit(2);
}

static int load(fmu_t *f, const char *library, const char *resources, const char *guid)
{
    void *handle = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (!handle) {
        fprintf(stderr, "loop: %s\n", dlerror());
        return 0;
    }
#define RESOLVE(function) \
    if (!(*(void **)&f->function = dlsym(handle, #function))) { \
        fprintf(stderr, "loop: %s\n", dlerror()); \
        return 0; \
    }
    FUNCTIONS(RESOLVE)
#undef RESOLVE
    static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    f->c = f->fmi2Instantiate(f->name, fmi2CoSimulation, guid, resources, &callbacks,
                              fmi2False, fmi2False);
    if (!f->c)
        fprintf(stderr, "loop: fmi2Instantiate of %s returned NULL\n", f->name);
    return f->c != NULL;
}

static void read_wiring(const char *path)
{
    FILE *file = fopen(path, "r");
    if (!file) {
        fprintf(stderr, "loop: cannot open %s\n", path);
        exit(2);
    }
    char line[4096], a[1024], b[1024], c[1024], d[1024];
    unsigned v1, v2;
    double value;
    while (fgets(line, sizeof line, file)) {
        char *hash = strchr(line, '#');
        if (hash)
            *hash = '\0';
        if (sscanf(line, " fmu %63s %1023s %1023s %1023s", a, b, c, d) == 4
            && n_fmus < MAX_FMUS) {
            fmu_t *f = &fmus[n_fmus++];
            memcpy(f->name, a, strlen(a) + 1);  /* %63s: it fits */
            if (!load(f, b, c, d))
                exit(1);
        } else if (sscanf(line, " set %1023s %u %lf", a, &v1, &value) == 3
                   && n_sets < MAX_LINKS) {
            sets[n_sets++] = (link_t){0, find(a), 0, v1, value};
        } else if (sscanf(line, " connect %1023s %u %1023s %u", a, &v1, b, &v2) == 4
                   && n_connections < MAX_LINKS) {
            connections[n_connections++] = (link_t){find(a), find(b), v1, v2, 0.0};
        } else if (sscanf(line, " record %1023s %u", a, &v1) == 2 && n_records < MAX_LINKS) {
            records[n_records++] = (link_t){0, find(a), 0, v1, 0.0};
        } else if (strspn(line, " \t\r\n") != strlen(line)) {
            fprintf(stderr, "loop: cannot read the wiring line '%s'\n", line);
            exit(2);
        }
    }
    fclose(file);
}

static int exchange(double t)
{
    for (int k = 0; k < n_connections; k++) {
        const link_t *l = &connections[k];
        double value;
        CHECK(fmus[l->from].fmi2GetReal(fmus[l->from].c, &l->from_vr, 1, &value));
        CHECK(fmus[l->to].fmi2SetReal(fmus[l->to].c, &l->to_vr, 1, &value));
    }
    printf("%.17g", t);
    for (int k = 0; k < n_records; k++) {
        double value;
        CHECK(fmus[records[k].to].fmi2GetReal(fmus[records[k].to].c, &records[k].to_vr, 1,
                                              &value));
        printf(",%.17g", value);
    }
    putchar('\n');
    return 0;
}

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: loop WIRING STEP STOP\n");
        return 2;
    }
    read_wiring(argv[1]);
    const double step = atof(argv[2]), stop = atof(argv[3]);
    const long n_steps = lround(stop / step);
    for (int k = 0; k < n_fmus; k++) {
        CHECK(fmus[k].fmi2SetupExperiment(fmus[k].c, fmi2False, 0.0, 0.0, fmi2True, stop));
        CHECK(fmus[k].fmi2EnterInitializationMode(fmus[k].c));
    }
    for (int k = 0; k < n_sets; k++)
        CHECK(fmus[sets[k].to].fmi2SetReal(fmus[sets[k].to].c, &sets[k].to_vr, 1,
                                           &sets[k].value));
    for (int k = 0; k < n_fmus; k++)
        CHECK(fmus[k].fmi2ExitInitializationMode(fmus[k].c));
    for (long s = 0; s < n_steps; s++) {
        const double t = (double)s * step;
        if (exchange(t))
            return 1;
        for (int k = 0; k < n_fmus; k++)
            CHECK(fmus[k].fmi2DoStep(fmus[k].c, t, step, fmi2True));
    }
    if (exchange((double)n_steps * step))
        return 1;
    for (int k = 0; k < n_fmus; k++) {
        CHECK(fmus[k].fmi2Terminate(fmus[k].c));
        fmus[k].fmi2FreeInstance(fmus[k].c);
    }
    return 0;
}
