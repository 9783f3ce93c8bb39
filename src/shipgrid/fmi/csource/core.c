/* shipgrid's plant as an FMI co-simulation FMU, the part FMI 2 and FMI 3 share (core.h,
 * docs/fmi.md).
 *
 * The right-hand side, its Jacobian, its time derivative along the inputs' rates and the unit
 * powers are CasADi-generated C (model.c, from GridModel.plant_rhs); config.h, written by
 * shipgrid.fmi.export, holds the sizes, the value references, the start values and the
 * topology. A step (core_do_step) integrates over the communication step by the Rosenbrock
 * method RODAS4 (Hairer & Wanner, "Solving ODEs II", IV.7: 6 stages, order 4, stiffly
 * accurate, L-stable; embedded order 3) with its error estimate weighted by
 * atol + rtol max(|y|, |y_new|) in the RMS norm, accepting a step at norm <= 1, in as many
 * internal steps as the error control asks, the last one ending on the communication point.
 */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core.h"

#define MAX_STEPS 1000000L

int core_fail(Core *m, const char *fmt, const char *what) {
    char msg[512];
    snprintf(msg, sizeof msg, fmt, what);
    if (m->report) m->report(m, 1, msg);
    return 1;
}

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

typedef int (*CasadiFn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

/* fn(x, u(t), w(t), a, p[, u', w']) into out */
static void eval(Core *m, CasadiFn fn, const double *x, double *out) {
    m->arg[0] = x;
    m->arg[1] = m->u;
    m->arg[2] = m->wl;
    m->arg[3] = m->a;
    m->arg[4] = m->r + VR_PAR;
    m->arg[5] = m->rd + VR_U;
    m->arg[6] = m->rd + VR_W;
    m->res[0] = out;
    fn(m->arg, m->res, m->iw, m->w, 0);
}

/* the inputs at time t: the values set at m->t extrapolated by their rates */
static void inputs_at(Core *m, double t) {
    int i;
    for (i = 0; i < NU; i++) m->u[i] = m->r[VR_U + i] + m->rd[VR_U + i] * (t - m->t);
    for (i = 0; i < NW; i++) m->wl[i] = m->r[VR_W + i] + m->rd[VR_W + i] * (t - m->t);
}

static void outputs(Core *m) {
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
static double rodas_step(Core *m, double t, double h, double atol) {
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
static int integrate(Core *m, double t1) {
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
            char at[32];
            snprintf(at, sizeof at, "%.9g", t);
            return core_fail(m, "doStep: the integrator failed at t = %s s (step size too small "
                             "or too many steps: the bus voltage collapsed?)", at);
        }
    }
    for (i = 0; i < NX; i++) m->r[VR_X + i] = m->y[i];
    m->h = h;
    return 0;
}

/* What moves, as shipgrid's Topology.activity: the buses joined by closed breakers form
 * islands; a bus is live on an island with a connected generator or battery (the first NU
 * units), else dead; a line moves when closed on a live island, a unit when connected on a
 * live bus. */
static void topology(Core *m) {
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
        int a = UNIT_BUS[i];
        while (parent[a] != a) a = parent[a];
        if (m->b[NL + i]) live[a] = 1;
    }
    for (i = 0; i < NB; i++) {
        int a = i;
        while (parent[a] != a) a = parent[a];
        m->a[i] = live[a];
    }
    for (l = 0; l < NL; l++) m->a[NB + l] = m->b[l] && m->a[LINE_SRC[l]] > 0.0;
    for (i = 0; i < NK; i++) m->a[NB + NL + i] = m->b[NL + i] && m->a[UNIT_BUS[i]] > 0.0;
}

/* The breakers and connections now: what they stop is zero from this instant on (a dead
 * bus's voltage, an open line's or a disconnected unit's current: GridModel.dead_state). */
static void apply_topology(Core *m) {
    char msg[256];
    int i;
    topology(m);
    for (i = 0; i < NA; i++) { /* the state's first NA rows are the buses, lines and units */
        if (i < NB && m->a[i] == 0.0 && m->r[VR_X + i] != 0.0 && m->report) {
            snprintf(msg, sizeof msg, "bus %s is dead (no generator or battery on its island): "
                     "its voltage is held at 0, its loads are shed", BUS_NAMES[i]);
            m->report(m, 0, msg);
        }
        m->r[VR_X + i] *= m->a[i];
    }
    memcpy(m->applied, m->b, sizeof m->applied);
}

void core_start(Core *m) {
    Report report = m->report;
    int logging = m->logging, i;
    memset(m, 0, sizeof(Core));
    m->report = report;
    m->logging = logging;
    for (i = 0; i < NREAL; i++) m->r[i] = START_REAL[i];
    for (i = 0; i < NB_BOOL; i++) m->b[i] = START_BOOL[i];
    m->rtol = m->r[VR_RTOL];
    m->phase = INSTANTIATED;
}

/* parameter i = value within its range (PARAM_MIN, PARAM_STRICT, PARAM_MAX: NaN in none) */
static int check_parameter(Core *m, int i, double value) {
    char msg[400];
    if ((PARAM_STRICT[i] ? value > PARAM_MIN[i] : value >= PARAM_MIN[i]) &&
        value <= PARAM_MAX[i])
        return 0;
    snprintf(msg, sizeof msg, "parameter %s = %g: must be %s", PARAM_NAMES[i], value,
             PARAM_RULE[i]);
    return core_fail(m, "%s", msg);
}

int core_get_real(Core *m, unsigned vr, double *value) {
    if (vr >= NREAL) return core_fail(m, "getReal: no Real variable with this %s", "value reference");
    *value = m->r[vr];
    return 0;
}

int core_set_real(Core *m, unsigned v, double value) {
    if (v >= NREAL) return core_fail(m, "setReal: no Real variable with this %s", "value reference");
    if (m->phase == STEPPING && v >= VR_PAR && v < VR_RTOL && PARAM_TUNABLE[v - VR_PAR]) {
        if (check_parameter(m, (int)(v - VR_PAR), value)) return 1; /* from the next step on */
    } else if ((v < VR_U || v >= VR_PAR) && m->phase == STEPPING)
        return core_fail(m, "setReal: %s can be set before initialization only (states, fixed "
                         "parameters, tolerances)", v < VR_U ? "an initial state" : "a parameter");
    if (v >= VR_P && v < VR_U) return core_fail(m, "setReal: the unit powers are %s", "computed");
    /* a rating's inf (the scenario's "none") is kept as the largest double, which clips
     * nothing all the same: at inf the clip's Jacobian would be NaN (0 times inf) */
    if (v >= VR_PAR && v < VR_RTOL && PARAM_MAX[v - VR_PAR] == HUGE_VAL && value == HUGE_VAL)
        value = DBL_MAX;
    m->r[v] = value;
    return 0;
}

int core_get_bool(Core *m, unsigned vr, int *value) {
    if (vr >= NB_BOOL) return core_fail(m, "getBoolean: no Boolean variable with this %s", "value reference");
    *value = m->b[vr];
    return 0;
}

int core_set_bool(Core *m, unsigned vr, int value) {
    if (vr >= NB_BOOL) return core_fail(m, "setBoolean: no Boolean variable with this %s", "value reference");
    m->b[vr] = value ? 1 : 0;
    return 0;
}

int core_set_rate(Core *m, unsigned vr, int order, double value) {
    if (vr < VR_U || vr >= VR_PAR) return core_fail(m, "setRealInputDerivatives: %s", "not an input");
    if (order != 1)
        return core_fail(m, "setRealInputDerivatives: %s", "first derivatives only (the "
                         "inputs are extrapolated linearly over a step)");
    m->rd[vr] = value;
    return 0;
}

int core_enter_init(Core *m, int tolerance_defined, double tolerance, double start) {
    if (m->phase != INSTANTIATED) return core_fail(m, "enterInitializationMode: %s", "twice");
    if (tolerance_defined && tolerance > 0.0) m->r[VR_RTOL] = tolerance;
    m->t = start;
    m->phase = INITIALIZATION;
    return 0;
}

/* every parameter within its range, each state of charge's bounds more than SOC_GAP apart
 * and its initial state within them */
static int check_parameters(Core *m) {
    char msg[400];
    const double *p = m->r + VR_PAR;
    int i;
    for (i = 0; i < NP; i++)
        if (check_parameter(m, i, p[i])) return 1;
    for (i = 0; i < NSOC; i++) {
        double lo = p[SOC_LOW[i]], hi = p[SOC_HIGH[i]], soc = m->r[VR_X + SOC_STATE[i]];
        if (!(hi - lo > SOC_GAP)) {
            snprintf(msg, sizeof msg, "parameters %s = %g and %s = %g: must leave more than %g "
                     "between them", PARAM_NAMES[SOC_LOW[i]], lo, PARAM_NAMES[SOC_HIGH[i]], hi,
                     SOC_GAP);
            return core_fail(m, "%s", msg);
        }
        if (!(soc >= lo && soc <= hi)) {
            snprintf(msg, sizeof msg, "%s = %g at the start: must lie within [%s, %s] = "
                     "[%g, %g]", STATE_NAMES[SOC_STATE[i]], soc, PARAM_NAMES[SOC_LOW[i]],
                     PARAM_NAMES[SOC_HIGH[i]], lo, hi);
            return core_fail(m, "%s", msg);
        }
    }
    return 0;
}

int core_exit_init(Core *m) {
    if (m->phase != INITIALIZATION)
        return core_fail(m, "exitInitializationMode: %s", "not initializing");
    if (check_parameters(m) != 0) {
        m->phase = BROKEN;
        return 1;
    }
    if (!(m->r[VR_RTOL] > 0.0) || !(m->r[VR_ATOL] > 0.0)) {
        m->phase = BROKEN;
        return core_fail(m, "integrator.rtol and integrator.atol must be > 0%s", "");
    }
    m->rtol = m->r[VR_RTOL];
    apply_topology(m);
    outputs(m);
    m->phase = STEPPING;
    return 0;
}

int core_do_step(Core *m, double t, double h) {
    int i, changed = 0;
    if (m->phase != STEPPING) return core_fail(m, "doStep: %s", "not initialized, or failed before");
    if (!(h >= 0.0)) return core_fail(m, "doStep: %s", "the communication step must be >= 0");
    if (fabs(t - m->t) > 1e-9 * fmax(1.0, fabs(t)))
        return core_fail(m, "doStep: %s", "the communication point is not the FMU's time");
    m->t = t;
    for (i = 0; i < NB_BOOL; i++) changed |= m->b[i] != m->applied[i];
    if (changed) apply_topology(m);
    m->has_rates = 0;
    for (i = VR_U; i < VR_PAR; i++) m->has_rates |= m->rd[i] != 0.0;
    if (integrate(m, t + h) != 0) {
        m->phase = BROKEN;
        return 1;
    }
    for (i = VR_U; i < VR_PAR; i++) m->r[i] += m->rd[i] * h;
    m->t = t + h;
    outputs(m);
    return 0;
}
