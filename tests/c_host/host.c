/* A minimal FMI 2.0 co-simulation host in plain C, for testing that the FMUs load and
 * run without Python in the host process.
 *
 *   host LIBRARY RESOURCE_URI GUID [-h STEP] [-T STOP] [-r VR=VALUE] [-i VR=VALUE]
 *        [-b VR=0|1] [-f FILE] [-l] [-E] -o VR[,VR...]
 *
 * -r, -i, -b set a Real, Integer or Boolean variable in initialization mode; FILE holds
 * the same settings one per line ("r 3 0.5", "i 7 12", "b 9 1", '#' starts a comment).
 * Runs fixed steps of STEP (default 0.01 s) from 0 to STOP (default 1 s) and prints
 * "time" and the Real outputs -o as CSV, one row per communication point. -l turns the
 * FMU's debug logging on; -E prints the process environment to stderr before the
 * library is loaded and after it is unloaded ("env-before: NAME=VALUE" ...). Exits
 * with 0, or 1 after the first FMI call that does not return fmi2OK.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2_abi.h"
#include "host_logger.h"

#define MAX_VALUES 256

extern char **environ;


typedef struct {
    char type;
    fmi2ValueReference vr;
    double value;
} setting_t;

static setting_t settings[MAX_VALUES];
static int n_settings;
static fmi2ValueReference outputs[MAX_VALUES];
static size_t n_outputs;

static void usage(const char *why)
{
    fprintf(stderr, "host: %s\nusage: host LIBRARY RESOURCE_URI GUID [-h STEP] [-T STOP] "
                    "[-r VR=VALUE] [-i VR=VALUE] [-b VR=0|1] [-f FILE] [-l] [-E] -o VR[,VR...]\n",
            why);
    exit(2);
}

static void add_setting(char type, const char *text)
{
    unsigned vr;
    double value;
    if (n_settings == MAX_VALUES || sscanf(text, "%u = %lf", &vr, &value) != 2)
        usage("a setting is VR=VALUE");
    settings[n_settings++] = (setting_t){type, vr, value};
}

static void read_settings(const char *path)
{
    FILE *file = fopen(path, "r");
    if (!file)
        usage("cannot open the settings file");
    char line[512], type;
    unsigned vr;
    double value;
    while (fgets(line, sizeof line, file)) {
        char *hash = strchr(line, '#');
        if (hash)
            *hash = '\0';
        if (sscanf(line, " %c %u %lf", &type, &vr, &value) == 3) {
            char text[64];
            snprintf(text, sizeof text, "%u=%.17g", vr, value);
            add_setting(type, text);
        }
    }
    fclose(file);
}

static void add_outputs(char *list)
{
    for (char *item = strtok(list, ","); item; item = strtok(NULL, ",")) {
        if (n_outputs == MAX_VALUES)
            usage("too many outputs");
        outputs[n_outputs++] = (fmi2ValueReference)strtoul(item, NULL, 10);
    }
}

#define CHECK(call) \
    do { \
        fmi2Status status_ = (call); \
        if (status_ != fmi2OK) { \
            fprintf(stderr, "host: %s returned %s\n", #call, STATUS[status_]); \
            return 1; \
        } \
    } while (0)

static void *symbol(void *library, const char *name)
{
    void *f = dlsym(library, name);
    if (!f) {
        fprintf(stderr, "host: %s\n", dlerror());
        exit(1);
    }
    return f;
}

static void print_environment(const char *when)
{
    for (char **variable = environ; *variable; variable++)
        fprintf(stderr, "env-%s: %s\n", when, *variable);
}

#define LOAD(name) __typeof__(&name) p_##name = (__typeof__(&name))symbol(library, #name)

static int print_row(fmi2Component c, __typeof__(&fmi2GetReal) get, double t)
{
    fmi2Real values[MAX_VALUES];
    if (n_outputs && get(c, outputs, n_outputs, values) != fmi2OK)
        return 0;
    printf("%.17g", t);
    for (size_t k = 0; k < n_outputs; k++)
        printf(",%.17g", values[k]);
    putchar('\n');
    return 1;
}

int main(int argc, char **argv)
{
    if (argc < 4)
        usage("LIBRARY, RESOURCE_URI and GUID are required");
    const char *path = argv[1], *resources = argv[2], *guid = argv[3];
    double step = 0.01, stop = 1.0;
    int option, logging = 0, show_environment = 0;
    optind = 4;
    while ((option = getopt(argc, argv, "h:T:r:i:b:f:o:lE")) != -1) {
        switch (option) {
        case 'h': step = atof(optarg); break;
        case 'T': stop = atof(optarg); break;
        case 'r': case 'i': case 'b': add_setting((char)option, optarg); break;
        case 'f': read_settings(optarg); break;
        case 'o': add_outputs(optarg); break;
        case 'l': logging = 1; break;
        case 'E': show_environment = 1; break;
        default: usage("unknown option");
        }
    }

    if (show_environment)
        print_environment("before");
    void *library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!library) {
        fprintf(stderr, "host: %s\n", dlerror());
        return 1;
    }
    LOAD(fmi2Instantiate);
    LOAD(fmi2FreeInstance);
    LOAD(fmi2SetupExperiment);
    LOAD(fmi2EnterInitializationMode);
    LOAD(fmi2ExitInitializationMode);
    LOAD(fmi2SetReal);
    LOAD(fmi2SetInteger);
    LOAD(fmi2SetBoolean);
    LOAD(fmi2GetReal);
    LOAD(fmi2DoStep);
    LOAD(fmi2Terminate);

    const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = p_fmi2Instantiate("host", fmi2CoSimulation, guid, resources,
                                        &callbacks, fmi2False,
                                        logging ? fmi2True : fmi2False);
    if (!c) {
        fprintf(stderr, "host: fmi2Instantiate returned NULL\n");
        return 1;
    }
    CHECK(p_fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, stop));
    CHECK(p_fmi2EnterInitializationMode(c));
    for (int k = 0; k < n_settings; k++) {
        const setting_t *s = &settings[k];
        if (s->type == 'r') {
            CHECK(p_fmi2SetReal(c, &s->vr, 1, &s->value));
        } else {
            const fmi2Integer value = (fmi2Integer)s->value;
            if (s->type == 'i')
                CHECK(p_fmi2SetInteger(c, &s->vr, 1, &value));
            else
                CHECK(p_fmi2SetBoolean(c, &s->vr, 1, &value));
        }
    }
    CHECK(p_fmi2ExitInitializationMode(c));

    printf("time");
    for (size_t k = 0; k < n_outputs; k++)
        printf(",%u", outputs[k]);
    putchar('\n');
    const long n_steps = lround(stop / step);
    if (!print_row(c, p_fmi2GetReal, 0.0))
        return 1;
    for (long k = 0; k < n_steps; k++) {
        const double t = (double)k * step;
        CHECK(p_fmi2DoStep(c, t, step, fmi2True));
        if (!print_row(c, p_fmi2GetReal, (double)(k + 1) * step))
            return 1;
    }
    CHECK(p_fmi2Terminate(c));
    p_fmi2FreeInstance(c);
    dlclose(library);
    if (show_environment)
        print_environment("after");
    return 0;
}
