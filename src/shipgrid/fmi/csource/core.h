/* shipgrid's plant behind an FMI co-simulation API: the part FMI 2 and FMI 3 share
 * (docs/fmi.md). core.c holds the variables, the embedded RODAS4 integrator and the
 * topology of the breakers and the units' connections; fmu2.c and fmu3.c are the two thin
 * APIs around it.
 *
 * Real value references: [states | unit powers | dV inputs | load inputs | parameters (the
 * grid's values and limits, checked at exitInitializationMode; the tunable ones, the droop
 * gains, also when set while stepping) | integrator rtol, atol]; the Booleans are the
 * breakers closed_<line> 0..NL-1, then the connections connected_<unit> NL..NL+NK-1 (FMI 2
 * counts them apart from the Reals; FMI 3, whose value references are unique, numbers them
 * from NREAL).
 */
#ifndef SHIPGRID_CORE_H
#define SHIPGRID_CORE_H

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

typedef enum { INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED, BROKEN } Phase;

struct Core;
/* How the API reports a message: error 1 for an error (category logStatusError), 0 else */
typedef void (*Report)(struct Core *m, int error, const char *msg);

typedef struct Core {
    Report report;
    Phase phase;
    int logging;
    double r[NREAL];   /* every Real variable, by value reference */
    double rd[NREAL];  /* the inputs' first time derivatives */
    int b[NB_BOOL];       /* the breakers, then the connections */
    int applied[NB_BOOL]; /* those the state was last made consistent with */
    double t, h;      /* time; the integrator's next step */
    double rtol;
    long steps, rejected;
    const casadi_real *arg[ARG_SIZE];
    casadi_real *res[RES_SIZE];
    casadi_int iw[IW_SIZE];
    casadi_real w[W_SIZE];
    double a[NA];     /* what moves (1) or is held (0): each bus, line, unit (Topology.activity) */
    double y[NX], yn[NX], yi[NX], k[STAGES][NX], f[NX], ft[NX], J[NX * NX], G[NX * NX];
    double u[NU_1], wl[NW_1];
    int piv[NX];
    int has_rates;
} Core;

/* Each returns 0 on success, 1 on an error (reported through m->report). */
void core_start(Core *m);  /* the start values, phase INSTANTIATED; keeps report, logging */
int core_fail(Core *m, const char *fmt, const char *what);
int core_get_real(Core *m, unsigned vr, double *value);
int core_set_real(Core *m, unsigned vr, double value);
int core_get_bool(Core *m, unsigned vr, int *value);
int core_set_bool(Core *m, unsigned vr, int value);
int core_set_rate(Core *m, unsigned vr, int order, double value);
int core_enter_init(Core *m, int tolerance_defined, double tolerance, double start);
int core_exit_init(Core *m);
int core_do_step(Core *m, double t, double h);

#endif
