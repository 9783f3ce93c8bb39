/* shipgrid's plant as an FMI 2.0 co-simulation FMU (docs/fmi.md).
 *
 * The right-hand side, its Jacobian, its time derivative along the inputs' rates and the unit
 * powers are CasADi-generated C (model.c, from GridModel.plant_rhs); config.h, written by
 * shipgrid.fmi.export, holds the sizes, the value references, the start values and the
 * topology. fmi2DoStep integrates over the communication step by the Rosenbrock method RODAS4
 * (Hairer & Wanner, "Solving ODEs II", IV.7: 6 stages, order 4, stiffly accurate, L-stable;
 * embedded order 3) with its error estimate weighted by atol + rtol max(|y|, |y_new|) in the
 * RMS norm, accepting a step at norm <= 1, in as many internal steps as the error control
 * asks, the last one ending on the communication point.
 *
 * Real value references: [states | unit powers | dV inputs | load inputs | parameters |
 * integrator rtol, atol]; Boolean value references: the breakers closed_<line>.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "config.h"
#include "model.h"

#define VR_X 0
#define VR_P (VR_X + NX)
#define VR_U (VR_P + NK)
#define VR_W (VR_U + NU)
#define VR_PAR (VR_W + NW)
#define VR_RTOL (VR_PAR + NP)
#define VR_ATOL (VR_RTOL + 1)
#define NREAL (VR_ATOL + 1)

#define STAGES 6
#define MAX_STEPS 1000000L

/* RODAS4 in the form G K_i = f(t + alpha_i h, y + sum_j A_ij K_j) + sum_j C_ij/h K_j
 * + h gamma_i df/dt, G = I/(h gamma) - J; y_new = y + sum_i M_i K_i, error = sum_i E_i K_i. */
static const double ROS_GAMMA = 0.25;
static const double ROS_ALPHA[STAGES] = {0.0, 0.386, 0.210, 0.630, 1.0, 1.0};
static const double ROS_GAMMAS[STAGES] = {0.25, -0.1043, 0.1035, -0.0362, 0.0, 0.0};
static const double ROS_A[STAGES][STAGES] = {
    {0, 0, 0, 0, 0, 0},
    {1.544, 0, 0, 0, 0, 0},
    {0.9466785280815826, 0.2557011698983284, 0, 0, 0, 0},
    {3.314825187068521, 2.896124015972201, 0.9986419139977817, 0, 0, 0},
    {1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 0, 0},
    {1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0, 0}};
static const double ROS_C[STAGES][STAGES] = {
    {0, 0, 0, 0, 0, 0},
    {-5.6688, 0, 0, 0, 0, 0},
    {-2.430093356833875, -0.2063599157091915, 0, 0, 0, 0},
    {-0.1073529058151375, -9.594562251023355, -20.47028614809616, 0, 0, 0},
    {7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160, 0, 0},
    {8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136,
     -6.058818238834054, 0}};
static const double ROS_M[STAGES] = {1.221224509226641, 6.019134481288629, 12.53708332932087,
                                     -0.6878860361058950, 1.0, 1.0};
static const double ROS_E[STAGES] = {0, 0, 0, 0, 0, 1.0};

typedef enum { INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED, BROKEN } Phase;

typedef struct {
    fmi2CallbackFunctions cb;
    char name[128];
    Phase phase;
    int logging;
    double r[NREAL];   /* every Real variable, by value reference */
    double rd[NREAL];  /* the inputs' first time derivatives */
    fmi2Boolean b[NB_BOOL];
    fmi2Boolean applied[NB_BOOL]; /* the breakers the state was last made consistent with */
    double t, h;      /* time; the integrator's next step */
    double rtol;
    long steps, rejected;
    const casadi_real *arg[ARG_SIZE];
    casadi_real *res[RES_SIZE];
    casadi_int iw[IW_SIZE];
    casadi_real w[W_SIZE];
    double c[NB_BOOL];
    double y[NX], yn[NX], yi[NX], k[STAGES][NX], f[NX], ft[NX], J[NX * NX], G[NX * NX];
    double u[NU_1], wl[NW_1];
    int piv[NX];
    int has_rates;
} Model;

static void say(Model *m, fmi2Status status, const char *fmt, const char *what) {
    char msg[512];
    if (!m->cb.logger || (status == fmi2OK && !m->logging)) return;
    snprintf(msg, sizeof msg, fmt, what);
    m->cb.logger(m->cb.componentEnvironment, m->name, status,
                 status == fmi2OK ? "logAll" : "logStatusError", "%s", msg);
}

static fmi2Status fail(Model *m, const char *fmt, const char *what) {
    say(m, fmi2Error, fmt, what);
    return fmi2Error;
}

typedef int (*CasadiFn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

/* fn(x, u(t), w(t), c, p[, u', w']) into out */
static void eval(Model *m, CasadiFn fn, const double *x, double *out) {
    m->arg[0] = x;
    m->arg[1] = m->u;
    m->arg[2] = m->wl;
    m->arg[3] = m->c;
    m->arg[4] = m->r + VR_PAR;
    m->arg[5] = m->rd + VR_U;
    m->arg[6] = m->rd + VR_W;
    m->res[0] = out;
    fn(m->arg, m->res, m->iw, m->w, 0);
}

/* the inputs at time t: the values set at m->t extrapolated by their rates */
static void inputs_at(Model *m, double t) {
    int i;
    for (i = 0; i < NU; i++) m->u[i] = m->r[VR_U + i] + m->rd[VR_U + i] * (t - m->t);
    for (i = 0; i < NW; i++) m->wl[i] = m->r[VR_W + i] + m->rd[VR_W + i] * (t - m->t);
}

static void outputs(Model *m) {
    inputs_at(m, m->t);
    eval(m, sgfmu_powers, m->r + VR_X, m->r + VR_P);
}

/* LU factorisation with partial pivoting of the column-major n x n matrix a; 0 if singular */
static int lu(double *a, int *piv, int n) {
    int i, j, k, p;
    for (k = 0; k < n; k++) {
        double big = 0.0;
        p = k;
        for (i = k; i < n; i++)
            if (fabs(a[i + k * n]) > big) big = fabs(a[i + k * n]), p = i;
        if (big == 0.0 || !isfinite(big)) return 0;
        piv[k] = p;
        if (p != k)
            for (j = 0; j < n; j++) {
                double s = a[k + j * n];
                a[k + j * n] = a[p + j * n];
                a[p + j * n] = s;
            }
        for (i = k + 1; i < n; i++) {
            double l = a[i + k * n] /= a[k + k * n];
            if (l != 0.0)
                for (j = k + 1; j < n; j++) a[i + j * n] -= l * a[k + j * n];
        }
    }
    return 1;
}

static void lu_solve(const double *a, const int *piv, int n, double *b) {
    int i, j;
    for (i = 0; i < n; i++) {
        double s = b[piv[i]];
        b[piv[i]] = b[i];
        b[i] = s;
        for (j = 0; j < i; j++) b[i] -= a[i + j * n] * b[j];
    }
    for (i = n - 1; i >= 0; i--) {
        for (j = i + 1; j < n; j++) b[i] -= a[i + j * n] * b[j];
        b[i] /= a[i + i * n];
    }
}

/* One RODAS4 step of length h from (t, y) into m->yn; the weighted RMS error (inf if it failed) */
static double rodas_step(Model *m, double t, double h, double atol) {
    int i, j, s;
    double err = 0.0;
    inputs_at(m, t);
    eval(m, sgfmu_jac, m->y, m->J);
    if (m->has_rates) eval(m, sgfmu_dfdt, m->y, m->ft);
    for (i = 0; i < NX * NX; i++) m->G[i] = -m->J[i];
    for (i = 0; i < NX; i++) m->G[i + i * NX] += 1.0 / (h * ROS_GAMMA);
    if (!lu(m->G, m->piv, NX)) return INFINITY;
    for (s = 0; s < STAGES; s++) {
        for (i = 0; i < NX; i++) {
            double y = m->y[i];
            for (j = 0; j < s; j++) y += ROS_A[s][j] * m->k[j][i];
            m->yi[i] = y;
        }
        inputs_at(m, t + ROS_ALPHA[s] * h);
        eval(m, sgfmu_rhs, m->yi, m->f);
        for (i = 0; i < NX; i++) {
            double v = m->f[i];
            for (j = 0; j < s; j++) v += ROS_C[s][j] / h * m->k[j][i];
            if (m->has_rates) v += h * ROS_GAMMAS[s] * m->ft[i];
            m->k[s][i] = v;
        }
        lu_solve(m->G, m->piv, NX, m->k[s]);
    }
    for (i = 0; i < NX; i++) {
        double yn = m->y[i], e = 0.0, sc;
        for (s = 0; s < STAGES; s++) yn += ROS_M[s] * m->k[s][i], e += ROS_E[s] * m->k[s][i];
        m->yn[i] = yn;
        sc = atol + m->rtol * fmax(fabs(m->y[i]), fabs(yn));
        err += (e / sc) * (e / sc);
    }
    err = sqrt(err / NX);
    return isfinite(err) ? err : INFINITY;
}

/* Integrate the state from m->t to t1 with step-size control */
static fmi2Status integrate(Model *m, double t1) {
    double t = m->t, h = m->h, atol = m->r[VR_ATOL];
    long steps = 0;
    int i;
    memcpy(m->y, m->r + VR_X, sizeof m->y);
    if (!(h > 0.0)) h = fmin(1e-5, t1 - t);
    while (t < t1) {
        double hs = h, err, fac;
        int last = 0;
        if (t + 1.01 * hs >= t1) hs = t1 - t, last = 1;
        err = rodas_step(m, t, hs, atol);
        fac = err > 0.0 ? 0.9 * pow(err, -0.25) : 6.0;
        fac = fmin(6.0, fmax(0.2, fac));
        if (err <= 1.0) {
            t = last ? t1 : t + hs;
            memcpy(m->y, m->yn, sizeof m->y);
            m->steps++;
            if (!last || hs * fac < h) h = hs * fac;
        } else {
            m->rejected++;
            h = hs * fmin(fac, 0.5);
        }
        if (++steps > MAX_STEPS || h < 1e-14 * fmax(1.0, fabs(t)) || !isfinite(h)) {
            for (i = 0; i < NX; i++) m->r[VR_X + i] = m->y[i];
            m->h = h;
            return fail(m, "doStep: the integrator failed at t = %s (step size too small or "
                        "too many steps: the bus voltage collapsed?)", "");
        }
    }
    for (i = 0; i < NX; i++) m->r[VR_X + i] = m->y[i];
    m->h = h;
    return fmi2OK;
}

/* Every bus must be on an island with a generator or battery; name the first that is not. */
static int dead_bus(Model *m) {
    int parent[NB], live[NB], i, l;
    for (i = 0; i < NB; i++) parent[i] = i, live[i] = 0;
    for (l = 0; l < NL; l++) {
        if (m->b[l]) {
            int a = LINE_SRC[l], b = LINE_DST[l];
            while (parent[a] != a) a = parent[a];
            while (parent[b] != b) b = parent[b];
            if (a != b) parent[a > b ? a : b] = a > b ? b : a;
        }
    }
    for (i = 0; i < NU; i++) {
        int a = SOURCE_BUS[i];
        while (parent[a] != a) a = parent[a];
        live[a] = 1;
    }
    for (i = 0; i < NB; i++) {
        int a = i;
        while (parent[a] != a) a = parent[a];
        if (!live[a]) return i;
    }
    return -1;
}

/* The breakers now: open lines carry no current from this instant on. */
static fmi2Status apply_breakers(Model *m) {
    int l, bus = dead_bus(m);
    if (bus >= 0)
        return fail(m, "the breakers leave bus %s without a generator or battery on its "
                    "island (a dead bus): this FMU does not model dead buses", BUS_NAMES[bus]);
    for (l = 0; l < NL; l++) {
        m->c[l] = m->b[l] ? 1.0 : 0.0;
        if (!m->b[l]) m->r[VR_X + LINE_STATE + l] = 0.0;
        m->applied[l] = m->b[l];
    }
    return fmi2OK;
}

/* ---- FMI 2 API --------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                               const fmi2String categories[]) {
    (void)n;
    (void)categories;
    ((Model *)c)->logging = on;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String location, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging) {
    Model *m;
    int i;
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
    m = (Model *)cb->allocateMemory(1, sizeof(Model));
    if (!m) return NULL;
    memset(m, 0, sizeof(Model));
    m->cb = *cb;
    snprintf(m->name, sizeof m->name, "%s", name ? name : "");
    m->logging = logging;
    for (i = 0; i < NREAL; i++) m->r[i] = START_REAL[i];
    for (i = 0; i < NL; i++) m->b[i] = START_BOOL[i];
    m->rtol = m->r[VR_RTOL];
    m->phase = INSTANTIATED;
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Model *m = (Model *)c;
    if (m) m->cb.freeMemory(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Model *m = (Model *)c;
    (void)stopTimeDefined;
    (void)stopTime;
    if (m->phase != INSTANTIATED) return fail(m, "setupExperiment: not after %s", "initialization");
    if (toleranceDefined && tolerance > 0.0) m->r[VR_RTOL] = tolerance;
    m->t = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Model *m = (Model *)c;
    if (m->phase != INSTANTIATED) return fail(m, "enterInitializationMode: %s", "twice");
    m->phase = INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Model *m = (Model *)c;
    int i;
    if (m->phase != INITIALIZATION) return fail(m, "exitInitializationMode: %s", "not initializing");
    for (i = 0; i < NP; i++)
        if (!(m->r[VR_PAR + i] > 0.0 || (m->r[VR_PAR + i] == 0.0 && PARAM_MAY_BE_ZERO[i])) ||
            !isfinite(m->r[VR_PAR + i])) {
            m->phase = BROKEN;
            return fail(m, "parameter %s must be a finite positive number", PARAM_NAMES[i]);
        }
    if (!(m->r[VR_RTOL] > 0.0) || !(m->r[VR_ATOL] > 0.0)) {
        m->phase = BROKEN;
        return fail(m, "integrator.rtol and integrator.atol must be > 0%s", "");
    }
    m->rtol = m->r[VR_RTOL];
    if (apply_breakers(m) != fmi2OK) {
        m->phase = BROKEN;
        return fmi2Error;
    }
    outputs(m);
    m->phase = STEPPING;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ((Model *)c)->phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Model *m = (Model *)c;
    fmi2CallbackFunctions cb = m->cb;
    char name[128];
    int logging = m->logging, i;
    memcpy(name, m->name, sizeof name);
    memset(m, 0, sizeof(Model));
    m->cb = cb;
    memcpy(m->name, name, sizeof name);
    m->logging = logging;
    for (i = 0; i < NREAL; i++) m->r[i] = START_REAL[i];
    for (i = 0; i < NL; i++) m->b[i] = START_BOOL[i];
    m->rtol = m->r[VR_RTOL];
    m->phase = INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       fmi2Real value[]) {
    Model *m = (Model *)c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] >= NREAL) return fail(m, "getReal: no Real variable with this %s", "value reference");
        value[i] = m->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real value[]) {
    Model *m = (Model *)c;
    size_t i;
    for (i = 0; i < n; i++) {
        fmi2ValueReference v = vr[i];
        if (v >= NREAL) return fail(m, "setReal: no Real variable with this %s", "value reference");
        if ((v < VR_U || v >= VR_PAR) && m->phase == STEPPING)
            return fail(m, "setReal: %s can be set before initialization only (states, "
                        "parameters, tolerances)", v < VR_U ? "an initial state" : "a parameter");
        if (v >= VR_P && v < VR_U) return fail(m, "setReal: the unit powers are %s", "computed");
        m->r[v] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean value[]) {
    Model *m = (Model *)c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] >= NL) return fail(m, "getBoolean: no Boolean variable with this %s", "value reference");
        value[i] = m->b[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean value[]) {
    Model *m = (Model *)c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] >= NL) return fail(m, "setBoolean: no Boolean variable with this %s", "value reference");
        m->b[vr[i]] = value[i] ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return n ? fail((Model *)c, "getInteger: this FMU has no Integer %s", "variables") : fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return n ? fail((Model *)c, "setInteger: this FMU has no Integer %s", "variables") : fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String value[]) {
    (void)vr;
    (void)value;
    return n ? fail((Model *)c, "getString: this FMU has no String %s", "variables") : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String value[]) {
    (void)vr;
    (void)value;
    return n ? fail((Model *)c, "setString: this FMU has no String %s", "variables") : fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return fail((Model *)c, "getFMUstate: %s", "not supported (canGetAndSetFMUstate=false)");
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    return fail((Model *)c, "setFMUstate: %s", "not supported (canGetAndSetFMUstate=false)");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return fail((Model *)c, "freeFMUstate: %s", "not supported (canGetAndSetFMUstate=false)");
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)s;
    (void)size;
    return fail((Model *)c, "serializedFMUstateSize: %s", "not supported");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte data[],
                                 size_t size) {
    (void)s;
    (void)data;
    (void)size;
    return fail((Model *)c, "serializeFMUstate: %s", "not supported");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte data[], size_t size,
                                   fmi2FMUstate *s) {
    (void)data;
    (void)size;
    (void)s;
    return fail((Model *)c, "deSerializeFMUstate: %s", "not supported");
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
    return fail((Model *)c, "getDirectionalDerivative: %s",
                "not supported (providesDirectionalDerivative=false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t n, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    Model *m = (Model *)c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] < VR_U || vr[i] >= VR_PAR)
            return fail(m, "setRealInputDerivatives: %s", "not an input");
        if (order[i] != 1)
            return fail(m, "setRealInputDerivatives: %s", "first derivatives only (the "
                        "inputs are extrapolated linearly over a step)");
        m->rd[vr[i]] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    return n ? fail((Model *)c, "getRealOutputDerivatives: %s",
                    "not supported (maxOutputDerivativeOrder=0)") : fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Model *m = (Model *)c;
    fmi2Status status;
    int i, changed = 0;
    (void)noSetPrior;
    if (m->phase != STEPPING) return fail(m, "doStep: %s", "not initialized, or failed before");
    if (!(h >= 0.0)) return fail(m, "doStep: %s", "the communication step must be >= 0");
    if (fabs(t - m->t) > 1e-9 * fmax(1.0, fabs(t)))
        return fail(m, "doStep: %s", "the communication point is not the FMU's time");
    m->t = t;
    for (i = 0; i < NL; i++) changed |= m->b[i] != m->applied[i];
    if (changed && apply_breakers(m) != fmi2OK) return fmi2Error;
    m->has_rates = 0;
    for (i = VR_U; i < VR_PAR; i++) m->has_rates |= m->rd[i] != 0.0;
    status = integrate(m, t + h);
    if (status != fmi2OK) {
        m->phase = BROKEN;
        return status;
    }
    for (i = VR_U; i < VR_PAR; i++) m->r[i] += m->rd[i] * h;
    m->t = t + h;
    outputs(m);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return fail((Model *)c, "cancelStep: %s", "doStep is synchronous");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    return fail((Model *)c, "getStatus: %s", "doStep is synchronous");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Model *m = (Model *)c;
    if (s != fmi2LastSuccessfulTime) return fail(m, "getRealStatus: %s", "unsupported kind");
    *value = m->t;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    return fail((Model *)c, "getIntegerStatus: %s", "not supported");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s;
    (void)value;
    return fail((Model *)c, "getBooleanStatus: %s", "not supported");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    return fail((Model *)c, "getStringStatus: %s", "not supported");
}
