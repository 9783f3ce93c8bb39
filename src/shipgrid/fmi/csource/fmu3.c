/* shipgrid's plant as an FMI 3.0 co-simulation FMU: the FMI 3 API around core.c (the
 * variables, the embedded RODAS4 integrator, the breakers and trips; docs/fmi.md).
 *
 * Value references, unique across types: the Float64 variables 0..NREAL-1 as in core.h, then
 * the Booleans (the breakers closed_<line>, then the connections connected_<unit>)
 * NREAL..NREAL+NB_BOOL-1, then the independent variable
 * time (VR_TIME, read only). The inputs are held over a
 * communication step (FMI 3 has no input derivatives for co-simulation); there is no event
 * mode, no intermediate update and no early return.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "core.h"

#define VR_TIME (NREAL + NB_BOOL)

typedef struct {
    Core core; /* first: a Core * is an Instance * */
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    char name[128];
} Instance;

static void report(Core *core, int error, const char *msg) {
    Instance *m = (Instance *)core;
    if (!m->log || (!error && !core->logging)) return;
    m->log(m->env, error ? fmi3Error : fmi3OK, error ? "logStatusError" : "logAll", msg);
}

#define CORE(c) (&((Instance *)(c))->core)
#define STATUS(x) ((x) ? fmi3Error : fmi3OK)
#define fail(m, fmt, what) STATUS(core_fail(m, fmt, what))

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n,
                               const fmi3String categories[]) {
    (void)n;
    (void)categories;
    CORE(c)->logging = on;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
    fmi3Boolean logging, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference required[], size_t nRequired, fmi3InstanceEnvironment env,
    fmi3LogMessageCallback log, fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance *m;
    (void)resources;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)required;
    (void)intermediateUpdate;
    if (!token || strcmp(token, MODEL_GUID) != 0 || eventModeUsed || nRequired) {
        if (log)
            log(env, fmi3Error, "logStatusError",
                eventModeUsed ? "this FMU has no event mode (hasEventMode=false)"
                : nRequired   ? "this FMU has no intermediate update"
                              : "the instantiation token does not match this FMU's");
        return NULL;
    }
    m = (Instance *)calloc(1, sizeof(Instance));
    if (!m) return NULL;
    m->env = env;
    m->log = log;
    snprintf(m->name, sizeof m->name, "%s", name ? name : "");
    m->core.report = report;
    m->core.logging = logging;
    core_start(&m->core);
    return m;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token,
                                          fmi3String resources, fmi3Boolean visible,
                                          fmi3Boolean logging, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback log) {
    (void)name, (void)token, (void)resources, (void)visible, (void)logging;
    if (log) log(env, fmi3Error, "logStatusError", "this FMU is for co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
    fmi3Boolean logging, fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lock,
    fmi3UnlockPreemptionCallback unlock) {
    (void)name, (void)token, (void)resources, (void)visible, (void)logging;
    (void)clockUpdate, (void)lock, (void)unlock;
    if (log) log(env, fmi3Error, "logStatusError", "this FMU is for co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) { free(c); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)stopTimeDefined;
    (void)stopTime;
    return STATUS(core_enter_init(CORE(c), toleranceDefined, tolerance, startTime));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { return STATUS(core_exit_init(CORE(c))); }

fmi3Status fmi3Terminate(fmi3Instance c) {
    CORE(c)->phase = TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance c) {
    core_start(CORE(c));
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                          fmi3Float64 values[], size_t nValues) {
    size_t i;
    if (nValues != n) return fail(CORE(c), "getFloat64: %s", "one value per value reference");
    for (i = 0; i < n; i++)
        if (vr[i] == VR_TIME)
            values[i] = CORE(c)->t;
        else if (core_get_real(CORE(c), vr[i], &values[i]))
            return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                          const fmi3Float64 values[], size_t nValues) {
    size_t i;
    if (nValues != n) return fail(CORE(c), "setFloat64: %s", "one value per value reference");
    for (i = 0; i < n; i++)
        if (core_set_real(CORE(c), vr[i], values[i])) return fmi3Error;
    return fmi3OK;
}

/* a Boolean's value reference as the core's index (out of range: the core says so) */
static unsigned boolean(fmi3ValueReference vr) { return vr >= NREAL ? vr - NREAL : (unsigned)-1; }

fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                          fmi3Boolean values[], size_t nValues) {
    size_t i;
    if (nValues != n) return fail(CORE(c), "getBoolean: %s", "one value per value reference");
    for (i = 0; i < n; i++) {
        int b;
        if (core_get_bool(CORE(c), boolean(vr[i]), &b)) return fmi3Error;
        values[i] = b != 0;
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                          const fmi3Boolean values[], size_t nValues) {
    size_t i;
    if (nValues != n) return fail(CORE(c), "setBoolean: %s", "one value per value reference");
    for (i = 0; i < n; i++)
        if (core_set_bool(CORE(c), boolean(vr[i]), values[i])) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Core *m = CORE(c);
    int err = core_do_step(m, t, h);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = m->t;
    return STATUS(err);
}

/* ---- what this FMU does not support: fmi3Error, and why ------------------------------- */
/* (their parameters are unused by design) */
#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif

#define UNSUPPORTED(fn, why, ...)                                                   \
    fmi3Status fn(fmi3Instance c, __VA_ARGS__) { return fail(CORE(c), #fn ": %s", why); }
#define NO_VARIABLES(fn, type, qual)                                                   \
    fmi3Status fn(fmi3Instance c, const fmi3ValueReference vr[], size_t n, qual type v[], \
                  size_t nv) {                                                         \
        (void)vr, (void)v, (void)nv;                                                   \
        return n ? fail(CORE(c), #fn ": this FMU has no %s variables", #type) : fmi3OK;  \
    }

NO_VARIABLES(fmi3GetFloat32, fmi3Float32, )
NO_VARIABLES(fmi3GetInt8, fmi3Int8, )
NO_VARIABLES(fmi3GetUInt8, fmi3UInt8, )
NO_VARIABLES(fmi3GetInt16, fmi3Int16, )
NO_VARIABLES(fmi3GetUInt16, fmi3UInt16, )
NO_VARIABLES(fmi3GetInt32, fmi3Int32, )
NO_VARIABLES(fmi3GetUInt32, fmi3UInt32, )
NO_VARIABLES(fmi3GetInt64, fmi3Int64, )
NO_VARIABLES(fmi3GetUInt64, fmi3UInt64, )
NO_VARIABLES(fmi3GetString, fmi3String, )
NO_VARIABLES(fmi3SetFloat32, fmi3Float32, const)
NO_VARIABLES(fmi3SetInt8, fmi3Int8, const)
NO_VARIABLES(fmi3SetUInt8, fmi3UInt8, const)
NO_VARIABLES(fmi3SetInt16, fmi3Int16, const)
NO_VARIABLES(fmi3SetUInt16, fmi3UInt16, const)
NO_VARIABLES(fmi3SetInt32, fmi3Int32, const)
NO_VARIABLES(fmi3SetUInt32, fmi3UInt32, const)
NO_VARIABLES(fmi3SetInt64, fmi3Int64, const)
NO_VARIABLES(fmi3SetUInt64, fmi3UInt64, const)
NO_VARIABLES(fmi3SetString, fmi3String, const)

UNSUPPORTED(fmi3GetBinary, "no Binary variables", const fmi3ValueReference vr[], size_t n,
            size_t sizes[], fmi3Binary v[], size_t nv)
UNSUPPORTED(fmi3SetBinary, "no Binary variables", const fmi3ValueReference vr[], size_t n,
            const size_t sizes[], const fmi3Binary v[], size_t nv)
UNSUPPORTED(fmi3GetClock, "no clocks", const fmi3ValueReference vr[], size_t n, fmi3Clock v[])
UNSUPPORTED(fmi3SetClock, "no clocks", const fmi3ValueReference vr[], size_t n,
            const fmi3Clock v[])
UNSUPPORTED(fmi3GetNumberOfVariableDependencies, "not provided", fmi3ValueReference vr,
            size_t *n)
UNSUPPORTED(fmi3GetVariableDependencies, "not provided", fmi3ValueReference dependent,
            size_t e1[], fmi3ValueReference independents[], size_t e2[],
            fmi3DependencyKind kinds[], size_t n)
UNSUPPORTED(fmi3GetFMUState, "canGetAndSetFMUState=false", fmi3FMUState *s)
UNSUPPORTED(fmi3SetFMUState, "canGetAndSetFMUState=false", fmi3FMUState s)
UNSUPPORTED(fmi3FreeFMUState, "canGetAndSetFMUState=false", fmi3FMUState *s)
UNSUPPORTED(fmi3SerializedFMUStateSize, "canSerializeFMUState=false", fmi3FMUState s,
            size_t *size)
UNSUPPORTED(fmi3SerializeFMUState, "canSerializeFMUState=false", fmi3FMUState s,
            fmi3Byte data[], size_t size)
UNSUPPORTED(fmi3DeserializeFMUState, "canSerializeFMUState=false", const fmi3Byte data[],
            size_t size, fmi3FMUState *s)
UNSUPPORTED(fmi3GetDirectionalDerivative, "providesDirectionalDerivatives=false",
            const fmi3ValueReference u[], size_t nu, const fmi3ValueReference k[], size_t nk,
            const fmi3Float64 seed[], size_t ns, fmi3Float64 out[], size_t no)
UNSUPPORTED(fmi3GetAdjointDerivative, "providesAdjointDerivatives=false",
            const fmi3ValueReference u[], size_t nu, const fmi3ValueReference k[], size_t nk,
            const fmi3Float64 seed[], size_t ns, fmi3Float64 out[], size_t no)
UNSUPPORTED(fmi3GetIntervalDecimal, "no clocks", const fmi3ValueReference vr[], size_t n,
            fmi3Float64 v[], fmi3IntervalQualifier q[])
UNSUPPORTED(fmi3GetIntervalFraction, "no clocks", const fmi3ValueReference vr[], size_t n,
            fmi3UInt64 v[], fmi3UInt64 r[], fmi3IntervalQualifier q[])
UNSUPPORTED(fmi3GetShiftDecimal, "no clocks", const fmi3ValueReference vr[], size_t n,
            fmi3Float64 v[])
UNSUPPORTED(fmi3GetShiftFraction, "no clocks", const fmi3ValueReference vr[], size_t n,
            fmi3UInt64 v[], fmi3UInt64 r[])
UNSUPPORTED(fmi3SetIntervalDecimal, "no clocks", const fmi3ValueReference vr[], size_t n,
            const fmi3Float64 v[])
UNSUPPORTED(fmi3SetIntervalFraction, "no clocks", const fmi3ValueReference vr[], size_t n,
            const fmi3UInt64 v[], const fmi3UInt64 r[])
UNSUPPORTED(fmi3SetShiftDecimal, "no clocks", const fmi3ValueReference vr[], size_t n,
            const fmi3Float64 v[])
UNSUPPORTED(fmi3SetShiftFraction, "no clocks", const fmi3ValueReference vr[], size_t n,
            const fmi3UInt64 v[], const fmi3UInt64 r[])
UNSUPPORTED(fmi3UpdateDiscreteStates, "no event mode (hasEventMode=false)", fmi3Boolean *a,
            fmi3Boolean *b, fmi3Boolean *d, fmi3Boolean *e, fmi3Boolean *f, fmi3Float64 *g)
UNSUPPORTED(fmi3CompletedIntegratorStep, "co-simulation only", fmi3Boolean a,
            fmi3Boolean *b, fmi3Boolean *d)
UNSUPPORTED(fmi3SetTime, "co-simulation only", fmi3Float64 t)
UNSUPPORTED(fmi3SetContinuousStates, "co-simulation only", const fmi3Float64 x[], size_t n)
UNSUPPORTED(fmi3GetContinuousStateDerivatives, "co-simulation only", fmi3Float64 x[],
            size_t n)
UNSUPPORTED(fmi3GetEventIndicators, "co-simulation only", fmi3Float64 x[], size_t n)
UNSUPPORTED(fmi3GetContinuousStates, "co-simulation only", fmi3Float64 x[], size_t n)
UNSUPPORTED(fmi3GetNominalsOfContinuousStates, "co-simulation only", fmi3Float64 x[],
            size_t n)
UNSUPPORTED(fmi3GetNumberOfEventIndicators, "co-simulation only", size_t *n)
UNSUPPORTED(fmi3GetNumberOfContinuousStates, "co-simulation only", size_t *n)
UNSUPPORTED(fmi3GetOutputDerivatives, "maxOutputDerivativeOrder=0",
            const fmi3ValueReference vr[], size_t n, const fmi3Int32 orders[],
            fmi3Float64 v[], size_t nv)
UNSUPPORTED(fmi3ActivateModelPartition, "co-simulation only", fmi3ValueReference clock,
            fmi3Float64 t)

#define NO_MODE(fn, why) \
    fmi3Status fn(fmi3Instance c) { return fail(CORE(c), #fn ": %s", why); }
NO_MODE(fmi3EnterEventMode, "no event mode (hasEventMode=false)")
NO_MODE(fmi3EnterStepMode, "no event mode: the FMU is in step mode after initialization")
NO_MODE(fmi3EnterConfigurationMode, "no structural parameters")
NO_MODE(fmi3ExitConfigurationMode, "no structural parameters")
NO_MODE(fmi3EvaluateDiscreteStates, "no discrete states")
NO_MODE(fmi3EnterContinuousTimeMode, "co-simulation only")
