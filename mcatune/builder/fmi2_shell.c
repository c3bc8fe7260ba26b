/*
 * mcatune's generic FMI 2.0 Co-Simulation shell.
 *
 * One file for every FMU the exporter builds; the model itself comes from two generated
 * files: model_funcs.c/.h (CasADi code for the right-hand side, the outputs, the derived
 * parameters and the initial state) and model_config.h (sizes, defaults, GUID).
 *
 * Value references: 0 = solver_step_s, then the free parameters, the derived
 * (calculated) parameters, the inputs and the outputs, contiguous in that order.
 * fmi2DoStep integrates with fixed-step RK4 in ceil(h / solver_step_s) equal sub-steps
 * (the explicit midpoint rule when compiled with -DRK_ORDER=2). The state-independent part
 * of the right-hand side (mdl_ode_pre) is evaluated at the end of each sub-step (its start
 * is the previous end), at the middle it is the mean of the two (pre_sub_step).
 * Inputs are interpolated linearly inside a step when the master gave their first
 * derivative with fmi2SetRealInputDerivatives; the derivatives apply to the next step only
 * (they are cleared after it), so a master that never sets them gets held inputs.
 *
 * A nonlinear algebraic loop that only outputs depend on (N_Z unknowns z, e.g. a platform's
 * pose from its actuator lengths) is solved by Newton's method before the outputs are
 * evaluated: warm-started by quadratic extrapolation of its last three solutions, by chord
 * (simplified Newton) iterations with an LU factorisation (partial pivoting) of the Jacobian
 * kept from solve to solve; it is evaluated again when a solve contracted by less than
 * LOOP_REFRESH per iteration (the next solve starts with a fresh one) or by less than
 * LOOP_SLOW (at once). Converged when the correction computed from the residual at the
 * current z is at most LOOP_TOL (1 + max |z|): with a contraction theta < 1 the error of z is
 * then at most that over (1 - theta), and that of the corrected z, which is returned, theta
 * times less; no estimate of the contraction enters the test. Typically three residuals and
 * one Jacobian every ~20 solves (docs/exporter.md).
 *
 * The FMI 2.0 Co-Simulation state machine (FMI 2.0.4 standard, section 4.2.4; the checks
 * follow the structure of the modelica/Reference-FMUs: one mask of allowed states per
 * function): a call in a state that does not allow it, a NULL component or argument, an
 * unknown value reference, a write to an output, a calculated parameter or (after
 * initialisation) a fixed parameter, and a non-zero return of a generated CasADi function
 * return fmi2Error with a message and put the instance in the error state, from which only
 * fmi2Reset, fmi2SetFMUstate, fmi2FreeInstance and the getters (for diagnosis) lead on.
 * Setters check every value reference before they write any. Log categories:
 * logStatusError (every error message; on by default) and logFmiCall (one line per call;
 * on when instantiated with loggingOn), switched by fmi2SetDebugLogging.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model_config.h"
#include "model_funcs.h"

#define VR_STEP 0
#define VR_P (1)
#define VR_PD (VR_P + N_P)
#define VR_U (VR_PD + N_PD)
#define VR_Y (VR_U + N_U)
#define N_VR (VR_Y + N_Y)
#define NZ(n) ((n) > 0 ? (n) : 1)
#ifndef N_Z
#define N_Z 0
#define LOOP_NAMES ""
#endif
#ifndef N_W
#define N_W 0
#endif
#ifndef LOOP_TOL
#define LOOP_TOL 1e-10
#endif
#ifndef RK_ORDER
#define RK_ORDER 4
#endif
#ifndef W_INTERPOLATE
#define W_INTERPOLATE 0 /* unknown: evaluate mdl_ode_pre at the middle of a sub-step */
#endif
#define LOOP_MAX_ITER 50
#define N_HIST 4 /* solutions the first guess extrapolates (cubic) */
#define LOOP_SLOW 0.25 /* contraction per iteration above which the Jacobian is refreshed */
#ifndef LOOP_REFRESH
#define LOOP_REFRESH 0.01 /* contraction at which the next solve starts with a fresh one */
#endif

/* Fixed parameters (variability="fixed": "Numerical:" ones) may be set before the end of
 * initialisation only; the build writes their flags as P_FIXED when it defines HAVE_P_FIXED
 * (model.shell_config_lines). solver_step_s (value reference 0) is always fixed. */
#ifdef HAVE_P_FIXED
#define P_IS_FIXED(i) (P_FIXED[(i)] != 0)
#else
#define P_IS_FIXED(i) 0
#endif

/* The states of FMI 2.0 co-simulation (stepFailed and stepCanceled do not occur: fmi2DoStep
 * either completes or fails with fmi2Error), as bits so a function lists its allowed states. */
typedef enum {
    ST_INSTANTIATED = 1,
    ST_INIT = 2,
    ST_STEP = 4, /* stepComplete */
    ST_TERMINATED = 8,
    ST_ERROR = 16
} State;
#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_TERMINATED | ST_ERROR)

static const char *state_name(State s) {
    switch (s) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INIT: return "initializationMode";
    case ST_STEP: return "stepComplete";
    case ST_TERMINATED: return "terminated";
    default: return "error";
    }
}

/* Log categories, declared in modelDescription.xml (model_description.LOG_CATEGORIES). */
#define LOG_ERROR 1u
#define LOG_CALL 2u
#define LOG_ALL (LOG_ERROR | LOG_CALL)
static const char *const LOG_NAMES[] = {"logStatusError", "logFmiCall"};

typedef struct {
    double solver_step;
    double p[NZ(N_P + N_PD)];
    double u[NZ(N_U)];
    double du[NZ(N_U)];
    double y[NZ(N_Y)];
    double x[NZ(N_X)];
    double z[NZ(N_Z)];      /* the loop's unknowns: solution at the current time */
    double z_hist[N_HIST][NZ(N_Z)]; /* the last solutions, at t_hist[0] > t_hist[1] > ... */
    double t_hist[N_HIST];
    int n_hist;
    /* The loop's Jacobian dr/dz, LU-factorised in place (column-major; pivots, reciprocals
     * of U's diagonal), kept from solve to solve while jac_valid (chord iterations); part
     * of the data so that a restored FMU state iterates as the original did. */
    double jac[NZ(N_Z * N_Z)], inv_diag[NZ(N_Z)];
    int perm[NZ(N_Z)];
    int jac_valid;
    /* mdl_ode_pre at the end of the last sub-step (inputs w_u, time w_t), while w_valid:
     * the start of the next step reuses it when the master set the same inputs. Part of
     * the data (and so of an FMU state) so that a restored state replays bit for bit. */
    double w_end[NZ(N_W)], w_u[NZ(N_U)], w_t;
    int w_valid;
    double time;
    int p_dirty;
    int y_dirty;
    int x_dirty; /* initialisation mode: the initial state is to be (re)computed */
} Data;

/* What fmi2GetFMUstate saves: the data and the state machine's state, tagged so that
 * fmi2SetFMUstate and fmi2DeSerializeFMUstate recognise a state of this model. */
#define FMU_STATE_MAGIC 0x326574756e74636dULL /* "mcatune2" */
typedef struct {
    unsigned long long magic;
    char guid[64];
    State state;
    Data d;
} FmuState;

typedef struct {
    Data d;
    Data saved_init;
    State state;
    const fmi2CallbackFunctions *cb;
    char *name;
    unsigned log_mask;
    /* RK4 scratch */
    double k1[NZ(N_X)], k2[NZ(N_X)], k3[NZ(N_X)], k4[NZ(N_X)], xt[NZ(N_X)], ut[NZ(N_U)];
    /* the state-independent part of the derivatives at the start and the middle of a
     * sub-step (its end is d.w_end) */
    double w_a[NZ(N_W)], w_m[NZ(N_W)];
    /* Newton scratch: the residual, then the correction */
    double r[NZ(N_Z)], z0[NZ(N_Z)];
    /* CasADi work memory */
    const casadi_real **arg;
    casadi_real **res;
    casadi_int *iw;
    casadi_real *w;
} Instance;

static void logmsg(Instance *c, fmi2Status st, unsigned category, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    if (!c || !c->cb || !c->cb->logger || !(c->log_mask & category)) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    c->cb->logger(c->cb->componentEnvironment, c->name, st, category == LOG_CALL ? LOG_NAMES[1]
                  : LOG_NAMES[0], "%s", buf);
}

/* An error: the message, and the instance goes to the error state (FMI 2.0: after
 * fmi2Error only fmi2Reset, fmi2SetFMUstate or fmi2FreeInstance lead on). */
#define FAIL(c, ...)                                                                         \
    do {                                                                                     \
        logmsg((c), fmi2Error, LOG_ERROR, __VA_ARGS__);                                      \
        (c)->state = ST_ERROR;                                                               \
        return fmi2Error;                                                                    \
    } while (0)

/* The start of every function with a component: NULL check, state check, call log. */
#define BEGIN(fn, allowed)                                                                   \
    Instance *c = (Instance *)comp;                                                          \
    if (!c) return fmi2Error;                                                                \
    if (c->log_mask & LOG_CALL) logmsg(c, fmi2OK, LOG_CALL, "%s", fn);                      \
    if (!(c->state & (allowed)))                                                             \
        FAIL(c, "%s: not allowed in state %s", fn, state_name(c->state))

#define NOT_NULL(fn, ptr)                                                                    \
    if (!(ptr)) FAIL(c, "%s: argument %s must not be NULL", fn, #ptr)

typedef int (*CasadiFn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *,
                        int);

/* Call a generated CasADi function; 0 (with a message) if it returns non-zero. */
static int call5(Instance *c, CasadiFn f, const char *fname, const double *a0,
                 const double *a1, const double *a2, const double *a3, const double *a4,
                 double *r0, double *r1) {
    int ret;
    c->arg[0] = a0;
    c->arg[1] = a1;
    c->arg[2] = a2;
    c->arg[3] = a3;
    c->arg[4] = a4;
    c->res[0] = r0;
    c->res[1] = r1;
    ret = f(c->arg, c->res, c->iw, c->w, 0);
    if (ret != 0) {
        logmsg(c, fmi2Error, LOG_ERROR, "the generated function %s returned %d at t = %g",
               fname, ret, c->d.time);
        return 0;
    }
    return 1;
}

#define CALL5(c, f, a0, a1, a2, a3, a4, r0, r1) call5(c, f, #f, a0, a1, a2, a3, a4, r0, r1)
#define CALL3(c, f, a0, a1, a2, r0) call5(c, f, #f, a0, a1, a2, NULL, NULL, r0, NULL)
#define CALL1(c, f, a0, r0) call5(c, f, #f, a0, NULL, NULL, NULL, NULL, r0, NULL)

#if N_Z > 0
/* In-place LU with partial pivoting of the column-major n x n matrix a (the reciprocals of
 * U's diagonal in inv_diag, so the solves multiply instead of divide); 0 if singular. */
static int lu_factor(double *a, int *perm, double *inv_diag, int n) {
    int i, j, k, p;
    double m, t;
    for (k = 0; k < n; k++) {
        p = k;
        m = fabs(a[k + n * k]);
        for (i = k + 1; i < n; i++)
            if (fabs(a[i + n * k]) > m) {
                m = fabs(a[i + n * k]);
                p = i;
            }
        if (!(m > 0) || !isfinite(m)) return 0;
        perm[k] = p;
        if (p != k)
            for (j = 0; j < n; j++) {
                t = a[k + n * j];
                a[k + n * j] = a[p + n * j];
                a[p + n * j] = t;
            }
        inv_diag[k] = 1.0 / a[k + n * k];
        for (i = k + 1; i < n; i++) a[i + n * k] *= inv_diag[k];
        for (j = k + 1; j < n; j++) {
            t = a[k + n * j];
            if (t != 0.0)
                for (i = k + 1; i < n; i++) a[i + n * j] -= a[i + n * k] * t;
        }
    }
    return 1;
}

static void lu_solve(const double *a, const int *perm, const double *inv_diag, int n,
                     double *b) {
    int i, k;
    double t;
    for (k = 0; k < n; k++)
        if (perm[k] != k) {
            t = b[k];
            b[k] = b[perm[k]];
            b[perm[k]] = t;
        }
    for (k = 0; k < n; k++)
        for (i = k + 1; i < n; i++) b[i] -= a[i + n * k] * b[k];
    for (k = n - 1; k >= 0; k--) {
        b[k] *= inv_diag[k];
        for (i = 0; i < k; i++) b[i] -= a[i + n * k] * b[k];
    }
}
#endif

/* Solve the loop for z at the current time and state: 1 if converged, 0 if Newton does not
 * converge (z is then left at the last solution), -1 if a generated function failed. The
 * Jacobian kept in the data may be from an earlier solve (chord iterations, see the top of
 * the file); the stopping test uses the residual at the current z only. */
static int solve_loop(Instance *c) {
#if N_Z > 0
    Data *d = &c->d;
    double nrm, prev = 0.0, scale, theta = 0.0;
    int it, i, fresh = 0;
    if (d->n_hist >= 1 && d->time != d->t_hist[0]) {
        /* Lagrange extrapolation through the last solutions (cubic through four: at 10 ms
         * steps of a platform a median first-guess error of ~1e-8 against ~3e-7 for the
         * quadratic, so that most solves stop after two residuals instead of three) */
        double lag[N_HIST];
        int j, k;
        for (j = 0; j < d->n_hist; j++) {
            double num = 1.0, den = 1.0;
            for (k = 0; k < d->n_hist; k++)
                if (k != j) {
                    num *= d->time - d->t_hist[k];
                    den *= d->t_hist[j] - d->t_hist[k];
                }
            lag[j] = num / den;
        }
        for (i = 0; i < N_Z; i++) {
            double zi = 0.0;
            for (j = 0; j < d->n_hist; j++) zi += lag[j] * d->z_hist[j][i];
            d->z[i] = zi;
        }
    }
    memcpy(c->z0, d->z, sizeof c->z0);
    for (it = 0; it < LOOP_MAX_ITER; it++) {
        if (!d->jac_valid) {
            if (!CALL5(c, mdl_loop, d->z, d->x, d->u, d->p, &d->time, c->r, d->jac)) return -1;
            if (!lu_factor(d->jac, d->perm, d->inv_diag, N_Z)) break;
            d->jac_valid = 1;
            fresh = 1;
        } else {
            if (!CALL5(c, mdl_residual, d->z, d->x, d->u, d->p, &d->time, c->r, NULL))
                return -1;
        }
        lu_solve(d->jac, d->perm, d->inv_diag, N_Z, c->r);
        nrm = 0.0;
        scale = 1.0;
        for (i = 0; i < N_Z; i++) {
            d->z[i] -= c->r[i];
            if (fabs(c->r[i]) > nrm) nrm = fabs(c->r[i]);
            if (1.0 + fabs(d->z[i]) > scale) scale = 1.0 + fabs(d->z[i]);
        }
        if (!isfinite(nrm) && fresh) break;
        if (isfinite(nrm) && nrm <= LOOP_TOL * scale) goto converged;
        theta = prev > 0.0 ? nrm / prev : 0.0;
        if (!isfinite(nrm) || theta > LOOP_SLOW) {
            /* slow or diverging: a fresh Jacobian at the next iteration (and again while
             * the corrections keep shrinking slowly: Newton's method then), at the first
             * guess again if it was the kept one that led here (as every solve began before
             * chord iterations across solves; no ratio across that restart) */
            if (!fresh) {
                memcpy(d->z, c->z0, sizeof d->z);
                nrm = 0.0;
            }
            d->jac_valid = 0;
            theta = 0.0;
        }
        prev = nrm;
    }
    if (d->n_hist >= 1) memcpy(d->z, d->z_hist[0], sizeof d->z);
    return 0;
converged:
    if (theta > LOOP_REFRESH) d->jac_valid = 0;
    if (d->n_hist >= 1 && d->time == d->t_hist[0]) {
        memcpy(d->z_hist[0], d->z, sizeof d->z);
    } else {
        memmove(d->z_hist[1], d->z_hist[0], (N_HIST - 1) * sizeof d->z);
        memmove(d->t_hist + 1, d->t_hist, (N_HIST - 1) * sizeof d->t_hist[0]);
        memcpy(d->z_hist[0], d->z, sizeof d->z);
        d->t_hist[0] = d->time;
        if (d->n_hist < N_HIST) d->n_hist++;
    }
#else
    (void)c;
#endif
    return 1;
}

static int update_derived(Instance *c) {
    if (!c->d.p_dirty) return 1;
    if (N_PD > 0 && !CALL1(c, mdl_derive, c->d.p, c->d.p + N_P)) return 0;
    c->d.p_dirty = 0;
    c->d.w_valid = 0; /* mdl_ode_pre depends on the parameters */
    c->d.jac_valid = 0; /* and so does the loop's Jacobian */
    c->d.y_dirty = 1;
    return 1;
}

/* Every state finite: x * 0 is 0 for a finite x and NaN for an infinite or NaN one, so the
 * sum is 0 exactly when all are finite (one multiply-add per state, no branch). */
static int finite_state(Instance *c) {
    int i;
    double acc = 0.0;
    for (i = 0; i < N_X; i++) acc += c->d.x[i] * 0.0;
    return acc == 0.0;
}

/* Initialisation mode: the initial state (and the loop's first guess) from the current
 * parameters and inputs, recomputed whenever one of them was set, so that outputs read in
 * initialisation mode are those of the initial state. */
static int update_initial(Instance *c) {
    if (!update_derived(c)) return 0;
    if (!c->d.x_dirty) return 1;
    if ((N_X > 0 || N_Z > 0) &&
        !CALL5(c, mdl_init, c->d.u, c->d.p, &c->d.time, NULL, NULL, c->d.x, c->d.z))
        return 0;
    if (!finite_state(c)) {
        logmsg(c, fmi2Error, LOG_ERROR, "the initial state is not finite");
        return 0;
    }
    c->d.n_hist = 0;
    c->d.jac_valid = 0;
    c->d.w_valid = 0;
    c->d.x_dirty = 0;
    c->d.y_dirty = 1;
    return 1;
}

static int update_outputs(Instance *c) {
    int ok;
    if (c->state == ST_INIT && !update_initial(c)) return 0;
    if (!update_derived(c)) return 0;
    if (!c->d.y_dirty) return 1;
    ok = solve_loop(c);
    if (ok < 0) return 0;
    if (ok == 0) {
        logmsg(c, fmi2Error, LOG_ERROR, "the nonlinear loop in (%s) did not converge at t = %g",
               LOOP_NAMES, c->d.time);
        return 0;
    }
    if (N_Y > 0 && !CALL5(c, mdl_out, c->d.x, c->d.u, c->d.p, &c->d.time, c->d.z, c->d.y, NULL))
        return 0;
    c->d.y_dirty = 0;
    return 1;
}

/* The inputs at time t of the step that starts at t0 (linear when the master gave their
 * derivatives), into c->ut. */
static void inputs_at(Instance *c, double t, double t0) {
    int i;
    for (i = 0; i < N_U; i++) c->ut[i] = c->d.u[i] + c->d.du[i] * (t - t0);
}

/* The same input within rounding: the end of a step computes u + du h, the master then
 * sets the next sample itself; both differ in the last bits only. */
static int same_inputs(const double *a, const double *b) {
    int i;
    for (i = 0; i < N_U; i++)
        if (!(fabs(a[i] - b[i]) <= 1e-12 * (fabs(a[i]) + fabs(b[i])))) return 0;
    return 1;
}

/* mdl_ode_pre (the state-independent part of the right-hand side: for a platform the
 * inverse kinematics of the commanded pose) at the end t1 of a sub-step into d.w_end,
 * the start's value moved to c->w_a first, and at the middle into c->w_m. The inputs are
 * linear in time inside a step, so where w is affine in the inputs and the time the
 * middle's w is the mean of the start's and the end's, the same value up to rounding (a
 * washout's filter inputs); where it is smooth the mean differs by O(dt^2) (a platform's
 * inverse kinematics, its clamp to the stroke moved into mdl_ode by the exporter). Then
 * (W_INTERPOLATE, decided by the exporter) one evaluation per sub-step, else two.
 * The step's start reuses the previous step's end when the master set the same inputs
 * (before: 2n + 1 evaluations per step of n sub-steps). */
static int pre_sub_step(Instance *c, double t, double t1, double t0, int first) {
    Data *d = &c->d;
    int i;
    if (N_W == 0) return 1;
    if (first) {
        inputs_at(c, t, t0);
        if (!(d->w_valid && fabs(d->w_t - t) <= 1e-9 * (1.0 + fabs(t)) &&
              same_inputs(d->w_u, c->ut))) {
            if (!CALL3(c, mdl_ode_pre, c->ut, d->p, &t, d->w_end)) return 0;
        }
    }
    memcpy(c->w_a, d->w_end, sizeof c->w_a);
    inputs_at(c, t1, t0);
    d->w_valid = 0;
    if (!CALL3(c, mdl_ode_pre, c->ut, d->p, &t1, d->w_end)) return 0;
    memcpy(d->w_u, c->ut, sizeof d->w_u);
    d->w_t = t1;
    d->w_valid = 1;
#if W_INTERPOLATE
    for (i = 0; i < N_W; i++) c->w_m[i] = 0.5 * (c->w_a[i] + d->w_end[i]);
#else
    {
        double tm = 0.5 * (t + t1);
        (void)i;
        inputs_at(c, tm, t0);
        if (!CALL3(c, mdl_ode_pre, c->ut, d->p, &tm, c->w_m)) return 0;
    }
#endif
    return 1;
}

/* The right-hand side at time t with the inputs already in c->ut. */
static int rhs_ut(Instance *c, double t, const double *x, double *dx, const double *w) {
    return CALL5(c, mdl_ode, x, c->ut, c->d.p, &t, w, dx, NULL);
}

static int rhs(Instance *c, double t, const double *x, double *dx, double t0, const double *w) {
    inputs_at(c, t, t0);
    return rhs_ut(c, t, x, dx, w);
}

static void defaults(Instance *c) {
    int i;
    memset(&c->d, 0, sizeof c->d);
    c->d.solver_step = SOLVER_STEP_DEFAULT;
    for (i = 0; i < N_P; i++) c->d.p[i] = P_DEFAULT[i];
    for (i = 0; i < N_U; i++) c->d.u[i] = U_DEFAULT[i];
    c->d.p_dirty = 1;
    c->d.y_dirty = 1;
    c->d.x_dirty = 1;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean on, size_t n,
                               const fmi2String cats[]) {
    size_t i, k;
    unsigned mask;
    BEGIN("fmi2SetDebugLogging", ST_ANY);
    if (n == 0) {
        c->log_mask = on ? LOG_ALL : 0u;
        return fmi2OK;
    }
    NOT_NULL("fmi2SetDebugLogging", cats);
    mask = c->log_mask;
    for (i = 0; i < n; i++) {
        unsigned bit = 0;
        for (k = 0; k < sizeof LOG_NAMES / sizeof LOG_NAMES[0]; k++)
            if (cats[i] && strcmp(cats[i], LOG_NAMES[k]) == 0) bit = 1u << k;
        if (!bit)
            FAIL(c, "fmi2SetDebugLogging: unknown log category \"%s\" (this FMU has "
                 "logStatusError, logFmiCall)", cats[i] ? cats[i] : "(NULL)");
        mask = on ? (mask | bit) : (mask & ~bit);
    }
    c->log_mask = mask;
    return fmi2OK;
}

static void free_instance(Instance *c) {
    const fmi2CallbackFunctions *cb = c->cb;
    if (c->arg) cb->freeMemory((void *)c->arg);
    if (c->res) cb->freeMemory(c->res);
    if (c->iw) cb->freeMemory(c->iw);
    if (c->w) cb->freeMemory(c->w);
    if (c->name) cb->freeMemory(c->name);
    cb->freeMemory(c);
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging) {
    Instance *c;
    casadi_int sz_arg = 0, sz_res = 0, sz_iw = 0, sz_w = 0, a, r, iw, w;
    int (*work[7])(casadi_int *, casadi_int *, casadi_int *, casadi_int *) = {
        mdl_ode_work, mdl_ode_pre_work, mdl_out_work, mdl_derive_work, mdl_init_work,
        mdl_loop_work, mdl_residual_work};
    int k;
    const char *nm = name ? name : "";
    (void)resources;
    (void)visible;
    if (!cb || !cb->allocateMemory || !cb->freeMemory) {
        if (cb && cb->logger)
            cb->logger(cb->componentEnvironment, nm, fmi2Error, LOG_NAMES[0],
                       "fmi2Instantiate: allocateMemory and freeMemory are required");
        return NULL;
    }
    if (type != fmi2CoSimulation) {
        if (cb->logger)
            cb->logger(cb->componentEnvironment, nm, fmi2Error, LOG_NAMES[0],
                       "this FMU supports co-simulation only");
        return NULL;
    }
    if (!guid || strcmp(guid, MODEL_GUID) != 0) {
        if (cb->logger)
            cb->logger(cb->componentEnvironment, nm, fmi2Error, LOG_NAMES[0],
                       "GUID mismatch: expected %s", MODEL_GUID);
        return NULL;
    }
    for (k = 0; k < 7; k++) {
        work[k](&a, &r, &iw, &w);
        if (a > sz_arg) sz_arg = a;
        if (r > sz_res) sz_res = r;
        if (iw > sz_iw) sz_iw = iw;
        if (w > sz_w) sz_w = w;
    }
    if (sz_arg < 5) sz_arg = 5;
    if (sz_res < 2) sz_res = 2;
    c = (Instance *)cb->allocateMemory(1, sizeof(Instance));
    if (c) {
        memset(c, 0, sizeof *c);
        c->cb = cb;
        c->name = (char *)cb->allocateMemory(strlen(nm) + 1, 1);
        c->arg = (const casadi_real **)cb->allocateMemory((size_t)sz_arg,
                                                          sizeof(casadi_real *));
        c->res = (casadi_real **)cb->allocateMemory((size_t)sz_res, sizeof(casadi_real *));
        c->iw = (casadi_int *)cb->allocateMemory((size_t)(sz_iw + 1), sizeof(casadi_int));
        c->w = (casadi_real *)cb->allocateMemory((size_t)(sz_w + 1), sizeof(casadi_real));
    }
    if (!c || !c->name || !c->arg || !c->res || !c->iw || !c->w) {
        if (c) free_instance(c);
        if (cb->logger)
            cb->logger(cb->componentEnvironment, nm, fmi2Error, LOG_NAMES[0],
                       "fmi2Instantiate: out of memory (allocateMemory returned NULL)");
        return NULL;
    }
    strcpy(c->name, nm);
    c->log_mask = LOG_ERROR | (logging ? LOG_CALL : 0u);
    defaults(c);
    c->saved_init = c->d;
    c->state = ST_INSTANTIATED;
    logmsg(c, fmi2OK, LOG_CALL, "fmi2Instantiate");
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (!c) return;
    logmsg(c, fmi2OK, LOG_CALL, "fmi2FreeInstance");
    free_instance(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean tol_defined, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    BEGIN("fmi2SetupExperiment", ST_INSTANTIATED);
    (void)tol_defined;
    (void)tol;
    (void)stop_defined;
    (void)stop;
    if (!isfinite(start)) FAIL(c, "fmi2SetupExperiment: start time %g is not finite", start);
    c->d.time = start;
    c->d.x_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    BEGIN("fmi2EnterInitializationMode", ST_INSTANTIATED);
    c->state = ST_INIT;
    c->d.x_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    BEGIN("fmi2ExitInitializationMode", ST_INIT);
    if (!update_initial(c)) {
        c->state = ST_ERROR;
        return fmi2Error;
    }
    if (N_Z > 0 && !update_outputs(c)) {
        c->state = ST_ERROR;
        return fmi2Error;
    }
    c->state = ST_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    BEGIN("fmi2Terminate", ST_STEP);
    c->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    BEGIN("fmi2Reset", ST_ANY);
    c->d = c->saved_init;
    c->state = ST_INSTANTIATED;
    return fmi2OK;
}

/* The smallest and the largest of the value references (one pass: the setters' and getters'
 * common case, inputs or outputs only, is decided from the two). */
static void vr_range(const fmi2ValueReference vr[], size_t nvr, fmi2ValueReference *lo,
                     fmi2ValueReference *hi) {
    size_t i;
    fmi2ValueReference a = vr[0], b = vr[0];
    for (i = 1; i < nvr; i++) {
        if (vr[i] < a) a = vr[i];
        if (vr[i] > b) b = vr[i];
    }
    *lo = a;
    *hi = b;
}

/* Every value reference valid (before anything is read or written); hi is the largest. */
static int check_vr(Instance *c, const fmi2ValueReference vr[], size_t nvr, const char *fn,
                    fmi2ValueReference hi) {
    size_t i;
    if (hi < N_VR) return 1;
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_VR) {
            logmsg(c, fmi2Error, LOG_ERROR, "%s: unknown value reference %u", fn,
                   (unsigned)vr[i]);
            return 0;
        }
    }
    return 1;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    size_t i;
    fmi2ValueReference lo, hi;
    BEGIN("fmi2GetReal", ST_ANY);
    if (nvr == 0) return fmi2OK;
    NOT_NULL("fmi2GetReal", vr);
    NOT_NULL("fmi2GetReal", value);
    vr_range(vr, nvr, &lo, &hi);
    if (!check_vr(c, vr, nvr, "fmi2GetReal", hi)) {
        c->state = ST_ERROR;
        return fmi2Error;
    }
    /* FMI 2.0 has no getters in the instantiated state; this shell allows parameters there
     * (their values are known: mcatune reads defaults and geometry right after a reset),
     * not outputs and inputs, whose values need the initial state. */
    if (c->state == ST_INSTANTIATED)
        for (i = 0; i < nvr; i++)
            if (vr[i] >= VR_U)
                FAIL(c, "fmi2GetReal: value reference %u is an %s: not readable in state "
                     "instantiated (before fmi2EnterInitializationMode)", (unsigned)vr[i],
                     vr[i] >= VR_Y ? "output" : "input");
    if (c->state != ST_ERROR) { /* in the error state: the last values, for diagnosis */
        if (!update_derived(c) || (hi >= VR_Y && !update_outputs(c))) {
            c->state = ST_ERROR;
            return fmi2Error;
        }
    }
    if (lo >= VR_Y) { /* outputs only: the master loop's read after every step */
        for (i = 0; i < nvr; i++) value[i] = c->d.y[vr[i] - VR_Y];
        return fmi2OK;
    }
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r >= VR_Y) value[i] = c->d.y[r - VR_Y];
        else if (r == VR_STEP) value[i] = c->d.solver_step;
        else if (r < VR_U) value[i] = c->d.p[r - VR_P];
        else value[i] = c->d.u[r - VR_U];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    size_t i;
    int before_end_of_init;
    fmi2ValueReference lo, hi;
    BEGIN("fmi2SetReal", ST_INSTANTIATED | ST_INIT | ST_STEP);
    if (nvr == 0) return fmi2OK;
    NOT_NULL("fmi2SetReal", vr);
    NOT_NULL("fmi2SetReal", value);
    vr_range(vr, nvr, &lo, &hi);
    if (lo >= VR_U && hi < VR_Y) { /* inputs only: the master loop's write before every step */
        for (i = 0; i < nvr; i++) c->d.u[vr[i] - VR_U] = value[i];
        c->d.y_dirty = 1;
        c->d.x_dirty = 1;
        return fmi2OK;
    }
    if (!check_vr(c, vr, nvr, "fmi2SetReal", hi)) {
        c->state = ST_ERROR;
        return fmi2Error;
    }
    before_end_of_init = c->state & (ST_INSTANTIATED | ST_INIT);
    for (i = 0; i < nvr; i++) { /* check every value reference before writing any */
        fmi2ValueReference r = vr[i];
        if (r == VR_STEP) {
            if (!before_end_of_init)
                FAIL(c, "fmi2SetReal: solver_step_s (value reference 0) is a fixed parameter; "
                     "it cannot be set in state %s", state_name(c->state));
            if (!(value[i] > 0) || !isfinite(value[i]))
                FAIL(c, "fmi2SetReal: solver_step_s must be > 0, got %g", value[i]);
        } else if (r < VR_PD) {
            if (P_IS_FIXED(r - VR_P) && !before_end_of_init)
                FAIL(c, "fmi2SetReal: value reference %u is a fixed parameter; it cannot be "
                     "set in state %s", (unsigned)r, state_name(c->state));
        } else if (r < VR_U) {
            FAIL(c, "fmi2SetReal: value reference %u is a calculated parameter", (unsigned)r);
        } else if (r >= VR_Y) {
            FAIL(c, "fmi2SetReal: value reference %u is an output", (unsigned)r);
        }
    }
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r == VR_STEP) {
            c->d.solver_step = value[i];
        } else if (r < VR_PD) {
            c->d.p[r - VR_P] = value[i];
            c->d.p_dirty = 1;
            c->d.x_dirty = 1;
        } else {
            c->d.u[r - VR_U] = value[i];
            c->d.y_dirty = 1;
            c->d.x_dirty = 1;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    size_t i;
    BEGIN("fmi2SetRealInputDerivatives", ST_INSTANTIATED | ST_INIT | ST_STEP);
    if (nvr == 0) return fmi2OK;
    NOT_NULL("fmi2SetRealInputDerivatives", vr);
    NOT_NULL("fmi2SetRealInputDerivatives", order);
    NOT_NULL("fmi2SetRealInputDerivatives", value);
    for (i = 0; i < nvr; i++)
        if (vr[i] < VR_U || vr[i] >= VR_Y || order[i] != 1)
            FAIL(c, "fmi2SetRealInputDerivatives: only first derivatives of inputs (vr %u, "
                 "order %d)", (unsigned)vr[i], (int)order[i]);
    for (i = 0; i < nvr; i++) c->d.du[vr[i] - VR_U] = value[i];
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    BEGIN("fmi2GetRealOutputDerivatives", ST_STEP | ST_TERMINATED | ST_ERROR);
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    FAIL(c, "fmi2GetRealOutputDerivatives: output derivatives are not provided "
         "(maxOutputDerivativeOrder = 0)");
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t0, fmi2Real h, fmi2Boolean no_prior) {
    int n, k, i;
    double dt, t, t1;
    BEGIN("fmi2DoStep", ST_STEP);
    (void)no_prior;
    if (!(h > 0) || !isfinite(h)) FAIL(c, "fmi2DoStep: step size must be > 0, got %g", h);
    if (!(fabs(t0 - c->d.time) <= 1e-9 * (1.0 + fabs(t0))))
        FAIL(c, "fmi2DoStep: t = %.17g but the FMU is at %.17g", t0, c->d.time);
    if (!update_derived(c)) {
        c->state = ST_ERROR;
        return fmi2Error;
    }
    n = (int)ceil(h / c->d.solver_step - 1e-9);
    if (n < 1) n = 1;
    dt = h / n;
#if RK_ORDER == 2 /* explicit midpoint rule: a build option (BuildOptions.rk_order) */
    for (k = 0; k < n && N_X > 0; k++) {
        t = t0 + k * dt;
        if (!pre_sub_step(c, t, k + 1 == n ? t0 + h : t + dt, t0, k == 0)) goto failed;
        if (!rhs(c, t, c->d.x, c->k1, t0, c->w_a)) goto failed;
        for (i = 0; i < N_X; i++) c->xt[i] = c->d.x[i] + 0.5 * dt * c->k1[i];
        if (!rhs(c, t + 0.5 * dt, c->xt, c->k2, t0, c->w_m)) goto failed;
        for (i = 0; i < N_X; i++) c->d.x[i] += dt * c->k2[i];
    }
#else
    for (k = 0; k < n && N_X > 0; k++) {
        t = t0 + k * dt;
        t1 = k + 1 == n ? t0 + h : t + dt;
        if (!pre_sub_step(c, t, t1, t0, k == 0)) goto failed;
        if (!rhs(c, t, c->d.x, c->k1, t0, c->w_a)) goto failed;
        for (i = 0; i < N_X; i++) c->xt[i] = c->d.x[i] + 0.5 * dt * c->k1[i];
        if (!rhs(c, t + 0.5 * dt, c->xt, c->k2, t0, c->w_m)) goto failed;
        for (i = 0; i < N_X; i++) c->xt[i] = c->d.x[i] + 0.5 * dt * c->k2[i];
        if (!rhs_ut(c, t + 0.5 * dt, c->xt, c->k3, c->w_m)) goto failed; /* k2's inputs */
        for (i = 0; i < N_X; i++) c->xt[i] = c->d.x[i] + dt * c->k3[i];
        if (!rhs(c, t1, c->xt, c->k4, t0, c->d.w_end)) goto failed;
        for (i = 0; i < N_X; i++)
            c->d.x[i] += dt / 6.0 * (c->k1[i] + 2.0 * c->k2[i] + 2.0 * c->k3[i] + c->k4[i]);
    }
#endif
    for (i = 0; i < N_U; i++) {
        c->d.u[i] += c->d.du[i] * h;
        c->d.du[i] = 0.0;
    }
    c->d.time = t0 + h;
    c->d.y_dirty = 1;
    if (!finite_state(c)) FAIL(c, "the state became non-finite at t = %g", c->d.time);
    return fmi2OK;
failed:
    c->state = ST_ERROR;
    return fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
    BEGIN("fmi2CancelStep", ST_STEP);
    FAIL(c, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending, there is nothing to cancel");
}

/* FMU state: the data and the state machine's state, see FmuState. */
static int valid_state(const FmuState *s) {
    return s && s->magic == FMU_STATE_MAGIC && strcmp(s->guid, MODEL_GUID) == 0;
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *s) {
    FmuState *st;
    BEGIN("fmi2GetFMUstate", ST_INSTANTIATED | ST_INIT | ST_STEP | ST_TERMINATED);
    NOT_NULL("fmi2GetFMUstate", s);
    if (*s && !valid_state((FmuState *)*s))
        FAIL(c, "fmi2GetFMUstate: *FMUstate is not a state of this FMU (pass NULL for a new "
             "one)");
    st = *s ? (FmuState *)*s : (FmuState *)c->cb->allocateMemory(1, sizeof(FmuState));
    if (!st) FAIL(c, "fmi2GetFMUstate: out of memory (allocateMemory returned NULL)");
    memset(st, 0, sizeof *st);
    st->magic = FMU_STATE_MAGIC;
    strncpy(st->guid, MODEL_GUID, sizeof st->guid - 1);
    st->state = c->state;
    st->d = c->d;
    *s = st;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate s) {
    const FmuState *st = (const FmuState *)s;
    BEGIN("fmi2SetFMUstate", ST_ANY);
    NOT_NULL("fmi2SetFMUstate", s);
    if (!valid_state(st)) FAIL(c, "fmi2SetFMUstate: not a state of this FMU");
    c->d = st->d;
    c->state = st->state;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *s) {
    BEGIN("fmi2FreeFMUstate", ST_ANY);
    NOT_NULL("fmi2FreeFMUstate", s);
    if (!*s) return fmi2OK;
    if (!valid_state((FmuState *)*s)) FAIL(c, "fmi2FreeFMUstate: not a state of this FMU");
    ((FmuState *)*s)->magic = 0;
    c->cb->freeMemory(*s);
    *s = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate s, size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", ST_ANY);
    NOT_NULL("fmi2SerializedFMUstateSize", size);
    if (!valid_state((const FmuState *)s))
        FAIL(c, "fmi2SerializedFMUstateSize: not a state of this FMU");
    *size = sizeof(FmuState);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate s, fmi2Byte buf[],
                                 size_t size) {
    BEGIN("fmi2SerializeFMUstate", ST_ANY);
    NOT_NULL("fmi2SerializeFMUstate", buf);
    if (!valid_state((const FmuState *)s))
        FAIL(c, "fmi2SerializeFMUstate: not a state of this FMU");
    if (size != sizeof(FmuState))
        FAIL(c, "fmi2SerializeFMUstate: size %lu, expected %lu", (unsigned long)size,
             (unsigned long)sizeof(FmuState));
    memcpy(buf, s, sizeof(FmuState));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte buf[], size_t size,
                                   fmi2FMUstate *s) {
    FmuState tmp, *st;
    BEGIN("fmi2DeSerializeFMUstate", ST_ANY);
    NOT_NULL("fmi2DeSerializeFMUstate", buf);
    NOT_NULL("fmi2DeSerializeFMUstate", s);
    if (size != sizeof(FmuState))
        FAIL(c, "fmi2DeSerializeFMUstate: size %lu, expected %lu", (unsigned long)size,
             (unsigned long)sizeof(FmuState));
    memcpy(&tmp, buf, sizeof tmp);
    if (!valid_state(&tmp))
        FAIL(c, "fmi2DeSerializeFMUstate: the bytes are not a state of this FMU");
    if (*s && !valid_state((FmuState *)*s))
        FAIL(c, "fmi2DeSerializeFMUstate: *FMUstate is not a state of this FMU");
    st = *s ? (FmuState *)*s : (FmuState *)c->cb->allocateMemory(1, sizeof(FmuState));
    if (!st) FAIL(c, "fmi2DeSerializeFMUstate: out of memory (allocateMemory returned NULL)");
    *st = tmp;
    *s = st;
    return fmi2OK;
}

static fmi2Status no_variables(fmi2Component comp, const char *fn, size_t n, int allowed) {
    BEGIN(fn, allowed);
    if (n == 0) return fmi2OK;
    FAIL(c, "%s: this FMU has no such variables", fn);
}

#define GETTERS (ST_INIT | ST_STEP | ST_TERMINATED | ST_ERROR)
#define SETTERS (ST_INSTANTIATED | ST_INIT | ST_STEP)

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[]) {
    (void)vr;
    (void)v;
    return no_variables(c, "fmi2GetInteger", n, GETTERS);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[]) {
    (void)vr;
    (void)v;
    return no_variables(c, "fmi2GetBoolean", n, GETTERS);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[]) {
    (void)vr;
    (void)v;
    return no_variables(c, "fmi2GetString", n, GETTERS);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[]) {
    (void)vr;
    (void)v;
    return no_variables(c, "fmi2SetInteger", n, SETTERS);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[]) {
    (void)vr;
    (void)v;
    return no_variables(c, "fmi2SetBoolean", n, SETTERS);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[]) {
    (void)vr;
    (void)v;
    return no_variables(c, "fmi2SetString", n, SETTERS);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    BEGIN("fmi2GetDirectionalDerivative", GETTERS);
    (void)u;
    (void)nu;
    (void)z;
    (void)nz;
    (void)dv;
    (void)dz;
    FAIL(c, "fmi2GetDirectionalDerivative: not provided "
         "(providesDirectionalDerivative = false)");
}

/* Status queries: fmi2DoStep never returns fmi2Pending, so only the last successful time
 * is available; the others return fmi2Discard (FMI 2.0: "status not available"). */
#define STATUS_STATES (ST_STEP | ST_TERMINATED | ST_ERROR)
static fmi2Status no_status(fmi2Component comp, const char *fn, const void *v) {
    BEGIN(fn, STATUS_STATES);
    NOT_NULL(fn, v);
    logmsg(c, fmi2Discard, LOG_ERROR, "%s: status not available", fn);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    (void)s;
    return no_status(c, "fmi2GetStatus", v);
}
fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *v) {
    if (s != fmi2LastSuccessfulTime) return no_status(comp, "fmi2GetRealStatus", v);
    {
        BEGIN("fmi2GetRealStatus", STATUS_STATES);
        NOT_NULL("fmi2GetRealStatus", v);
        *v = c->d.time;
        return fmi2OK;
    }
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    (void)s;
    return no_status(c, "fmi2GetIntegerStatus", v);
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    (void)s;
    return no_status(c, "fmi2GetBooleanStatus", v);
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    (void)s;
    return no_status(c, "fmi2GetStringStatus", v);
}
