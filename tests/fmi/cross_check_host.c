/* An FMI 2.0 co-simulation importer in plain C that runs one FMU of a cross-check
 * folder the way the cross-check procedure asks, and writes what it computed.
 *
 *   cross_check_host LIBRARY RESOURCE_URI GUID MODEL_DIR OUT_CSV NAME=VR...
 *
 * MODEL_DIR is fmus/.../<Model>: the host reads <Model>_ref.opt (StartTime, StopTime,
 * StepSize), the column names of <Model>_ref.csv (the outputs to record) and, when it
 * exists, <Model>_in.csv (the inputs). NAME=VR gives the value reference of every Real
 * variable named in those files (from modelDescription.xml, read by the caller).
 *
 * Procedure: instantiate, setup the experiment, set the inputs at StartTime in
 * initialization mode, record the outputs at StartTime; then for t_k = StartTime +
 * k StepSize: set the inputs at t_k (linear interpolation of the input table, held
 * at its ends), fmi2DoStep(t_k, StepSize), record the outputs at t_(k+1).
 * OUT_CSV gets a quoted header and one row per communication point. Exit 0, 1 after
 * an FMI call that did not return fmi2OK, 2 for bad input.
 */
#include <dlfcn.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_abi.h"
#include "../c_host/host_logger.h"

#define MAX_COLUMNS 128
#define MAX_NAMES 512
#define MAX_LINE 65536


static void fail(int code, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    fputs("cross_check_host: ", stderr);
    vfprintf(stderr, format, args);
    fputc('\n', stderr);
    va_end(args);
    exit(code);
}

/* ----------------------------------------------------------------- value references */

static const char *var_names[MAX_NAMES];
static fmi2ValueReference var_vrs[MAX_NAMES];
static int n_vars;

static fmi2ValueReference vr_of(const char *name, const char *file)
{
    for (int k = 0; k < n_vars; k++)
        if (strcmp(var_names[k], name) == 0)
            return var_vrs[k];
    fail(2, "%s: column '%s' has no value reference (give NAME=VR)", file, name);
    return 0;
}

/* ----------------------------------------------------------------- CSV files */

typedef struct {
    int n_columns;           /* time plus the variables */
    char *names[MAX_COLUMNS];
    size_t n_rows;
    double *values;          /* n_rows x n_columns, row-major */
} table_t;

/* Splits a header line at commas; removes the double quotes and line ends. */
static int split_header(char *line, char **names, const char *file)
{
    int n = 0;
    for (char *item = strtok(line, ",\r\n"); item; item = strtok(NULL, ",\r\n")) {
        if (n == MAX_COLUMNS)
            fail(2, "%s: more than %d columns", file, MAX_COLUMNS);
        size_t len = strlen(item);
        if (len >= 2 && item[0] == '"' && item[len - 1] == '"') {
            item[len - 1] = '\0';
            item++;
        }
        names[n++] = strdup(item);
    }
    return n;
}

static table_t read_table(const char *path, int header_only)
{
    FILE *file = fopen(path, "r");
    if (!file)
        fail(2, "%s: %s", path, strerror(errno));
    static char line[MAX_LINE];
    table_t t = {0};
    if (!fgets(line, sizeof line, file))
        fail(2, "%s: no header line", path);
    t.n_columns = split_header(line, t.names, path);
    if (t.n_columns < 1 || strcmp(t.names[0], "time") != 0)
        fail(2, "%s: the first column must be 'time'", path);
    size_t capacity = 0;
    while (!header_only && fgets(line, sizeof line, file)) {
        if (strspn(line, " \t\r\n") == strlen(line))
            continue; /* a blank line, such as a final one */
        if (t.n_rows == capacity) {
            capacity = capacity ? 2 * capacity : 1024;
            t.values = realloc(t.values, capacity * t.n_columns * sizeof(double));
            if (!t.values)
                fail(2, "%s: out of memory", path);
        }
        char *cursor = line;
        for (int c = 0; c < t.n_columns; c++) {
            char *end;
            errno = 0;
            const double value = strtod(cursor, &end);
            if (end == cursor || errno)
                fail(2, "%s: row %zu, column %d is not a number", path, t.n_rows + 2, c + 1);
            t.values[t.n_rows * t.n_columns + c] = value;
            cursor = end + (*end == ',');
        }
        if (t.n_rows && t.values[t.n_rows * t.n_columns] < t.values[(t.n_rows - 1) * t.n_columns])
            fail(2, "%s: time decreases at row %zu", path, t.n_rows + 2);
        t.n_rows++;
    }
    fclose(file);
    return t;
}

/* Column c of table t at time x: linear interpolation, held before the first and after
 * the last row. */
static double interpolate(const table_t *t, int c, double x)
{
    const int w = t->n_columns;
    const double *v = t->values;
    if (x < v[0])
        return v[c];
    for (size_t r = 0; r < t->n_rows; r++) {
        const double t1 = v[r * w];
        if (x == t1) {
            /* A breakpoint: its value, not a rounded blend; at a repeated time (a jump)
             * the value after the jump, as fmpy applies it. */
            while (r + 1 < t->n_rows && v[(r + 1) * w] == x)
                r++;
            return v[r * w + c];
        }
        if (x < t1) { /* r >= 1 here, and t0 < x < t1 */
            const double t0 = v[(r - 1) * w], a = (x - t0) / (t1 - t0);
            return v[(r - 1) * w + c] + a * (v[r * w + c] - v[(r - 1) * w + c]);
        }
    }
    return v[(t->n_rows - 1) * w + c];
}

static double option(const char *path, const char *key)
{
    FILE *file = fopen(path, "r");
    if (!file)
        fail(2, "%s: %s", path, strerror(errno));
    char line[256], name[128];
    double value;
    while (fgets(line, sizeof line, file)) {
        if (sscanf(line, " %127[^, ] , %lf", name, &value) == 2 && strcmp(name, key) == 0) {
            fclose(file);
            return value;
        }
    }
    fail(2, "%s: no %s", path, key);
    return 0.0;
}

/* ----------------------------------------------------------------- the run */

static void *symbol(void *library, const char *name)
{
    void *f = dlsym(library, name);
    if (!f)
        fail(1, "%s", dlerror());
    return f;
}

#define LOAD(name) __typeof__(&name) p_##name = (__typeof__(&name))symbol(library, #name)

#define CHECK(call) \
    do { \
        fmi2Status status_ = (call); \
        if (status_ != fmi2OK) \
            fail(1, "%s returned %s", #call, STATUS[status_]); \
    } while (0)

int main(int argc, char **argv)
{
    if (argc < 6)
        fail(2, "usage: cross_check_host LIBRARY RESOURCE_URI GUID MODEL_DIR OUT_CSV "
                "NAME=VR...");
    const char *library_path = argv[1], *resources = argv[2], *guid = argv[3];
    const char *model_dir = argv[4], *out_path = argv[5];
    for (int k = 6; k < argc; k++) {
        char *eq = strrchr(argv[k], '=');
        if (!eq || n_vars == MAX_NAMES)
            fail(2, "'%s' is not NAME=VR", argv[k]);
        *eq = '\0';
        var_names[n_vars] = argv[k];
        var_vrs[n_vars++] = (fmi2ValueReference)strtoul(eq + 1, NULL, 10);
    }

    const char *model = strrchr(model_dir, '/') ? strrchr(model_dir, '/') + 1 : model_dir;
    char path[4096];
    snprintf(path, sizeof path, "%s/%s_ref.opt", model_dir, model);
    const double start = option(path, "StartTime"), stop = option(path, "StopTime");
    const double step = option(path, "StepSize");
    if (!(step > 0.0) || !(stop > start))
        fail(2, "%s: needs StopTime > StartTime and StepSize > 0", path);

    snprintf(path, sizeof path, "%s/%s_ref.csv", model_dir, model);
    const table_t ref = read_table(path, 1);
    const size_t n_out = (size_t)ref.n_columns - 1;
    fmi2ValueReference out_vrs[MAX_COLUMNS];
    for (size_t k = 0; k < n_out; k++)
        out_vrs[k] = vr_of(ref.names[k + 1], path);

    snprintf(path, sizeof path, "%s/%s_in.csv", model_dir, model);
    FILE *probe = fopen(path, "r");
    table_t in = {0};
    size_t n_in = 0;
    fmi2ValueReference in_vrs[MAX_COLUMNS];
    if (probe) {
        fclose(probe);
        in = read_table(path, 0);
        if (in.n_rows == 0)
            fail(2, "%s: no rows", path);
        n_in = (size_t)in.n_columns - 1;
        for (size_t k = 0; k < n_in; k++)
            in_vrs[k] = vr_of(in.names[k + 1], path);
    }

    void *library = dlopen(library_path, RTLD_NOW | RTLD_LOCAL);
    if (!library)
        fail(1, "%s", dlerror());
    LOAD(fmi2Instantiate);
    LOAD(fmi2FreeInstance);
    LOAD(fmi2SetupExperiment);
    LOAD(fmi2EnterInitializationMode);
    LOAD(fmi2ExitInitializationMode);
    LOAD(fmi2SetReal);
    LOAD(fmi2GetReal);
    LOAD(fmi2DoStep);
    LOAD(fmi2Terminate);

    FILE *out = fopen(out_path, "w");
    if (!out)
        fail(2, "%s: %s", out_path, strerror(errno));
    fputs("\"time\"", out);
    for (size_t k = 0; k < n_out; k++)
        fprintf(out, ",\"%s\"", ref.names[k + 1]);
    fputc('\n', out);

    const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = p_fmi2Instantiate(model, fmi2CoSimulation, guid, resources,
                                        &callbacks, fmi2False, fmi2False);
    if (!c)
        fail(1, "fmi2Instantiate returned NULL");
    fmi2Real inputs[MAX_COLUMNS], outputs[MAX_COLUMNS];
#define SET_INPUTS(t) \
    do { \
        for (size_t k = 0; k < n_in; k++) \
            inputs[k] = interpolate(&in, (int)k + 1, (t)); \
        if (n_in) \
            CHECK(p_fmi2SetReal(c, in_vrs, n_in, inputs)); \
    } while (0)
#define RECORD(t) \
    do { \
        CHECK(p_fmi2GetReal(c, out_vrs, n_out, outputs)); \
        fprintf(out, "%.17g", (t)); \
        for (size_t k = 0; k < n_out; k++) \
            fprintf(out, ",%.17g", outputs[k]); \
        fputc('\n', out); \
    } while (0)

    CHECK(p_fmi2SetupExperiment(c, fmi2False, 0.0, start, fmi2True, stop));
    CHECK(p_fmi2EnterInitializationMode(c));
    SET_INPUTS(start);
    CHECK(p_fmi2ExitInitializationMode(c));
    RECORD(start);
    const long n_steps = lround((stop - start) / step);
    for (long k = 0; k < n_steps; k++) {
        const double t = start + (double)k * step;
        SET_INPUTS(t);
        CHECK(p_fmi2DoStep(c, t, step, fmi2True));
        RECORD(start + (double)(k + 1) * step);
    }
    CHECK(p_fmi2Terminate(c));
    p_fmi2FreeInstance(c);
    fclose(out);
    return 0;
}
