/* shipgrid's plant as an FMI 2.0 co-simulation FMU: the FMI 2 API around core.c (the
 * variables, the embedded RODAS4 integrator, the breakers and trips; docs/fmi.md).
 *
 * Real value references: [states | unit powers | dV inputs | load inputs | parameters |
 * integrator rtol, atol]; Boolean value references: the breakers closed_<line>, then the
 * connections connected_<unit>.
 */
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "core.h"

typedef struct {
    Core core; /* first: a Core * is an Instance * */
    fmi2CallbackFunctions cb;
    char name[128];
} Instance;

static void report(Core *core, int error, const char *msg) {
    Instance *m = (Instance *)core;
    if (!m->cb.logger || (!error && !core->logging)) return;
    m->cb.logger(m->cb.componentEnvironment, m->name, error ? fmi2Error : fmi2OK,
                 error ? "logStatusError" : "logAll", "%s", msg);
}

#define CORE(c) (&((Instance *)(c))->core)
#define STATUS(x) ((x) ? fmi2Error : fmi2OK)
#define fail(m, fmt, what) STATUS(core_fail(m, fmt, what))

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                               const fmi2String categories[]) {
    (void)n;
    (void)categories;
    CORE(c)->logging = on;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String location, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging) {
    Instance *m;
    (void)location;
    (void)visible;
    if (!cb || !cb->allocateMemory || !cb->freeMemory) return NULL;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, MODEL_GUID) != 0) {
        if (cb->logger)
            cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError",
                       type != fmi2CoSimulation ? "this FMU is for co-simulation only"
                                                : "the GUID does not match this FMU's");
        return NULL;
    }
    m = (Instance *)cb->allocateMemory(1, sizeof(Instance));
    if (!m) return NULL;
    memset(m, 0, sizeof(Instance));
    m->cb = *cb;
    snprintf(m->name, sizeof m->name, "%s", name ? name : "");
    m->core.report = report;
    m->core.logging = logging;
    core_start(&m->core);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *m = (Instance *)c;
    if (m) m->cb.freeMemory(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Core *m = CORE(c);
    (void)stopTimeDefined;
    (void)stopTime;
    if (m->phase != INSTANTIATED) return fail(m, "setupExperiment: not after %s", "initialization");
    if (toleranceDefined && tolerance > 0.0) m->r[VR_RTOL] = tolerance;
    m->t = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Core *m = CORE(c);
    return STATUS(core_enter_init(m, 0, 0.0, m->t));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return STATUS(core_exit_init(CORE(c))); }

fmi2Status fmi2Terminate(fmi2Component c) {
    CORE(c)->phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    core_start(CORE(c));
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       fmi2Real value[]) {
    size_t i;
    for (i = 0; i < n; i++)
        if (core_get_real(CORE(c), vr[i], &value[i])) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real value[]) {
    size_t i;
    for (i = 0; i < n; i++)
        if (core_set_real(CORE(c), vr[i], value[i])) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean value[]) {
    size_t i;
    for (i = 0; i < n; i++) {
        int b;
        if (core_get_bool(CORE(c), vr[i], &b)) return fmi2Error;
        value[i] = b ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean value[]) {
    size_t i;
    for (i = 0; i < n; i++)
        if (core_set_bool(CORE(c), vr[i], value[i])) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return n ? fail(CORE(c), "getInteger: this FMU has no Integer %s", "variables") : fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return n ? fail(CORE(c), "setInteger: this FMU has no Integer %s", "variables") : fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String value[]) {
    (void)vr;
    (void)value;
    return n ? fail(CORE(c), "getString: this FMU has no String %s", "variables") : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String value[]) {
    (void)vr;
    (void)value;
    return n ? fail(CORE(c), "setString: this FMU has no String %s", "variables") : fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return fail(CORE(c), "getFMUstate: %s", "not supported (canGetAndSetFMUstate=false)");
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    return fail(CORE(c), "setFMUstate: %s", "not supported (canGetAndSetFMUstate=false)");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return fail(CORE(c), "freeFMUstate: %s", "not supported (canGetAndSetFMUstate=false)");
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)s;
    (void)size;
    return fail(CORE(c), "serializedFMUstateSize: %s", "not supported");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte data[],
                                 size_t size) {
    (void)s;
    (void)data;
    (void)size;
    return fail(CORE(c), "serializeFMUstate: %s", "not supported");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte data[], size_t size,
                                   fmi2FMUstate *s) {
    (void)data;
    (void)size;
    (void)s;
    return fail(CORE(c), "deSerializeFMUstate: %s", "not supported");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vu[],
                                        size_t nu, const fmi2ValueReference vk[], size_t nk,
                                        const fmi2Real dv[], fmi2Real df[]) {
    (void)vu;
    (void)nu;
    (void)vk;
    (void)nk;
    (void)dv;
    (void)df;
    return fail(CORE(c), "getDirectionalDerivative: %s",
                "not supported (providesDirectionalDerivative=false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t n, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    size_t i;
    for (i = 0; i < n; i++)
        if (core_set_rate(CORE(c), vr[i], order[i], value[i])) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    return n ? fail(CORE(c), "getRealOutputDerivatives: %s",
                    "not supported (maxOutputDerivativeOrder=0)") : fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    (void)noSetPrior;
    return STATUS(core_do_step(CORE(c), t, h));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return fail(CORE(c), "cancelStep: %s", "doStep is synchronous");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    return fail(CORE(c), "getStatus: %s", "doStep is synchronous");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Core *m = CORE(c);
    if (s != fmi2LastSuccessfulTime) return fail(m, "getRealStatus: %s", "unsupported kind");
    *value = m->t;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    return fail(CORE(c), "getIntegerStatus: %s", "not supported");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s;
    (void)value;
    return fail(CORE(c), "getBooleanStatus: %s", "not supported");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    return fail(CORE(c), "getStringStatus: %s", "not supported");
}
