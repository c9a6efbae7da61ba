/* A minimal FMI 3.0 co-simulation host in plain C, for testing that the FMI 3.0 FMUs
 * load and run without Python in the host process.
 *
 *   host3 LIBRARY RESOURCE_PATH TOKEN [-h STEP] [-T STOP] [-r VR=V1[:V2...]]
 *         [-i VR=VALUE] [-b VR=0|1] [-s] [-t] [-l] -o VR:N[,VR:N...]
 *
 * -r sets a Float64 variable (an array: its values separated by ':'), -i an Int32 and
 * -b a Boolean variable, in initialization mode. Runs fixed steps of STEP (default
 * 0.01 s) from 0 to STOP (default 1 s) and prints "time" and the N values of each
 * Float64 output -o as CSV, one row per communication point. -s, halfway, saves the
 * FMU state, serializes and deserializes it, runs to the end, restores the state and
 * runs the second half again: the CSV then has the second half twice. -t makes each
 * step (doStep, then the get of the outputs) on a new thread, started after the
 * previous one ended (not with -s). -l instantiates with loggingOn. Exits with 0, or 1 after the first FMI call that does not return
 * fmi3OK.
 */
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define MAX_VALUES 256

static const char *const STATUS[] = {"OK", "Warning", "Discard", "Error", "Fatal"};

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message)
{
    fprintf(stderr, "[%s] %s (%s): %s\n", STATUS[status], (const char *)env,
            category ? category : "", message ? message : "");
}

typedef struct {
    char type;
    fmi3ValueReference vr;
    double values[MAX_VALUES];
    size_t n;
} setting_t;

static setting_t settings[MAX_VALUES];
static int n_settings;
static fmi3ValueReference outputs[MAX_VALUES];
static size_t output_sizes[MAX_VALUES], n_outputs, n_output_values;

static void usage(const char *why)
{
    fprintf(stderr, "host3: %s\nusage: host3 LIBRARY RESOURCE_PATH TOKEN [-h STEP] "
                    "[-T STOP] [-r VR=V1[:V2...]] [-i VR=VALUE] [-b VR=0|1] [-s] [-t] "
                    "[-l] -o VR:N[,VR:N...]\n", why);
    exit(2);
}

static void add_setting(char type, char *text)
{
    setting_t *s = &settings[n_settings];
    char *values = strchr(text, '=');
    if (n_settings == MAX_VALUES || !values)
        usage("a setting is VR=VALUE");
    *values++ = '\0';
    s->type = type;
    s->vr = (fmi3ValueReference)strtoul(text, NULL, 10);
    for (char *v = strtok(values, ":"); v; v = strtok(NULL, ":")) {
        if (s->n == MAX_VALUES)
            usage("too many values");
        s->values[s->n++] = strtod(v, NULL);
    }
    n_settings++;
}

static void parse_outputs(char *text)
{
    for (char *item = strtok(text, ","); item; item = strtok(NULL, ",")) {
        unsigned vr, n;
        if (n_outputs == MAX_VALUES || sscanf(item, "%u:%u", &vr, &n) != 2)
            usage("an output is VR:N");
        outputs[n_outputs] = vr;
        output_sizes[n_outputs++] = n;
        n_output_values += n;
    }
}

/* One step of -t, run on a thread of its own. */
typedef struct {
    fmi3DoStepTYPE *do_step;
    fmi3GetFloat64TYPE *get;
    fmi3Instance c;
    double t, h;
    double *values;
    fmi3Status status;
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
} step_t;

static void *step_on_thread(void *arg)
{
    step_t *s = arg;
    s->status = s->do_step(s->c, s->t, s->h, fmi3True, &s->event, &s->terminate, &s->early,
                           &s->last);
    if (s->status == fmi3OK)
        s->status = s->get(s->c, outputs, n_outputs, s->values, n_output_values);
    return NULL;
}

#define LOAD(name) \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name); \
    if (!name) { fprintf(stderr, "host3: no %s in %s\n", #name, argv[1]); return 1; }

#define CHECK(call) do { \
        fmi3Status status_ = (call); \
        if (status_ != fmi3OK) { \
            fprintf(stderr, "host3: %s returned %s\n", #call, STATUS[status_]); \
            return 1; \
        } \
    } while (0)

int main(int argc, char **argv)
{
    if (argc < 4)
        usage("missing arguments");
    double h = 0.01, stop = 1.0;
    int state_round_trip = 0, hop = 0, logging = 0;
    for (int k = 4; k < argc; k++) {
        if (!strcmp(argv[k], "-s"))
            state_round_trip = 1;
        else if (!strcmp(argv[k], "-t"))
            hop = 1;
        else if (!strcmp(argv[k], "-l"))
            logging = 1;
        else if (k + 1 >= argc)
            usage("an option needs a value");
        else if (!strcmp(argv[k], "-h"))
            h = atof(argv[++k]);
        else if (!strcmp(argv[k], "-T"))
            stop = atof(argv[++k]);
        else if (!strcmp(argv[k], "-r"))
            add_setting('r', argv[++k]);
        else if (!strcmp(argv[k], "-i"))
            add_setting('i', argv[++k]);
        else if (!strcmp(argv[k], "-b"))
            add_setting('b', argv[++k]);
        else if (!strcmp(argv[k], "-o"))
            parse_outputs(argv[++k]);
        else
            usage("unknown option");
    }
    if (hop && state_round_trip)
        usage("-t and -s do not go together");
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "host3: %s\n", dlerror());
        return 1;
    }
    LOAD(fmi3InstantiateCoSimulation) LOAD(fmi3FreeInstance)
    LOAD(fmi3EnterInitializationMode) LOAD(fmi3ExitInitializationMode)
    LOAD(fmi3SetFloat64) LOAD(fmi3SetInt32) LOAD(fmi3SetBoolean) LOAD(fmi3GetFloat64)
    LOAD(fmi3DoStep) LOAD(fmi3Terminate) LOAD(fmi3GetFMUState) LOAD(fmi3SetFMUState)
    LOAD(fmi3FreeFMUState) LOAD(fmi3SerializedFMUStateSize) LOAD(fmi3SerializeFMUState)
    LOAD(fmi3DeserializeFMUState)

    char name[] = "host3";
    fmi3Instance c = fmi3InstantiateCoSimulation(name, argv[3], argv[2], fmi3False,
                                                 logging ? fmi3True : fmi3False, fmi3False,
                                                 fmi3False, NULL, 0,
                                                 name, logger, NULL);
    if (!c) {
        fprintf(stderr, "host3: fmi3InstantiateCoSimulation returned NULL\n");
        return 1;
    }
    CHECK(fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3True, stop));
    for (int k = 0; k < n_settings; k++) {
        const setting_t *s = &settings[k];
        if (s->type == 'r') {
            CHECK(fmi3SetFloat64(c, &s->vr, 1, s->values, s->n));
        } else if (s->type == 'i') {
            const fmi3Int32 v = (fmi3Int32)s->values[0];
            CHECK(fmi3SetInt32(c, &s->vr, 1, &v, 1));
        } else {
            const fmi3Boolean v = s->values[0] != 0.0;
            CHECK(fmi3SetBoolean(c, &s->vr, 1, &v, 1));
        }
    }
    CHECK(fmi3ExitInitializationMode(c));

    double values[MAX_VALUES];
    const long n_steps = lround(stop / h), half = n_steps / 2;
    fmi3FMUState saved = NULL;
    int restored = 0;
    printf("time");
    for (size_t k = 0; k < n_outputs; k++)
        for (size_t e = 0; e < output_sizes[k]; e++)
            printf(",%u[%zu]", outputs[k], e + 1);
    printf("\n");
    for (long n = 0; n <= n_steps; n++) {
        const double t = n * h;
        if (state_round_trip && n == half && !restored) {
            /* The state goes through its serialized bytes, as a host saving it would. */
            fmi3FMUState live = NULL;
            size_t size = 0;
            CHECK(fmi3GetFMUState(c, &live));
            CHECK(fmi3SerializedFMUStateSize(c, live, &size));
            fmi3Byte *bytes = malloc(size);
            CHECK(fmi3SerializeFMUState(c, live, bytes, size));
            CHECK(fmi3FreeFMUState(c, &live));
            CHECK(fmi3DeserializeFMUState(c, bytes, size, &saved));
            free(bytes);
        }
        if (!hop || n == 0)
            CHECK(fmi3GetFloat64(c, outputs, n_outputs, values, n_output_values));
        printf("%.17g", t);
        for (size_t k = 0; k < n_output_values; k++)
            printf(",%.17g", values[k]);
        printf("\n");
        if (n == n_steps && saved) {
            CHECK(fmi3SetFMUState(c, saved));
            CHECK(fmi3FreeFMUState(c, &saved));
            restored = 1;
            n = half - 1; /* the loop's n++ makes it half: the second half again */
            continue;
        }
        if (n < n_steps && hop) {
            step_t s = {fmi3DoStep, fmi3GetFloat64, c, t, (n + 1) * h - t, values, fmi3OK,
                        fmi3True, fmi3True, fmi3True, -1.0};
            pthread_t thread;
            if (pthread_create(&thread, NULL, step_on_thread, &s) || pthread_join(thread, NULL)) {
                fprintf(stderr, "host3: no thread\n");
                return 1;
            }
            if (s.status != fmi3OK || s.event || s.terminate || s.early) {
                fprintf(stderr, "host3: step at %.17g on its thread: status %s\n", t,
                        STATUS[s.status]);
                return 1;
            }
        } else if (n < n_steps) {
            fmi3Boolean event = fmi3True, terminate = fmi3True, early = fmi3True;
            fmi3Float64 last = -1.0;
            CHECK(fmi3DoStep(c, t, (n + 1) * h - t, fmi3True, &event, &terminate, &early,
                             &last));
            if (event || terminate || early || last != (n + 1) * h - t + t) {
                fprintf(stderr, "host3: fmi3DoStep at %.17g: eventHandlingNeeded %d, "
                                "terminateSimulation %d, earlyReturn %d, "
                                "lastSuccessfulTime %.17g\n", t, event, terminate, early,
                        last);
                return 1;
            }
        }
    }
    CHECK(fmi3Terminate(c));
    fmi3FreeInstance(c);
    dlclose(lib);
    return 0;
}
