/*
 * hqsym runtime: the hybrid quaternion tracking controller of Casau et al. for a fixed-rate loop.
 *
 * C99, no malloc, no global mutable state: everything lives in the caller's hqsym_controller_t.
 * Build with -DHQSYM_FLOAT32 for the single-precision variant (hqsym_real = float, links the
 * generated *_f32.c files); default is double. Every public function of the float32 build is
 * hqsym_<name>_f32 behind the public name hqsym_<name> (defines below): a translation unit that
 * sees the other precision's header fails to link instead of passing structs of the wrong size,
 * and the two builds link into one program side by side.
 *
 * The guarantees do not depend on the caller's floating-point flags: every finiteness check
 * (inputs, law outputs, next state, parameters) tests the IEEE-754 bit pattern, so -ffast-math and
 * -ffinite-math-only, which fold isfinite() and NaN comparisons away, cannot switch it off.
 *
 * Use (Crazyflie controller_lee.c / PX4 PositionControl style):
 *
 *   hqsym_controller_t ctl;
 *   hqsym_params_t prm;
 *   hqsym_params_default(&prm);            // the paper's gains; edit, then
 *   if (hqsym_init(&ctl, &prm) != HQSYM_OK) { ... }   // validates, then resets
 *   each tick:  status = hqsym_update(&ctl, &setpoint, &measurement, dt, &out);
 *
 * Conventions: quaternions scalar first [w, x, y, z], R(q) maps body to world; world e3 points
 * DOWN (gravity +g e3, thrust along -R(q) e3); body rates in the body frame; SI units.
 *
 * update(): 1. validates the inputs (finite, within HQSYM_MAX_* bounds, 0 < dt <= HQSYM_DT_MAX,
 * |q| and |qd| within HQSYM_QUAT_NORM_TOL of 1) and normalises the quaternions; 2. lifts q and qd
 * to the sign consistent with the previous accepted call; 3. evaluates the generated law once and
 * applies the jump h <- -h when h eta1 <= -delta (the law is affine in h: omega = omega_a +
 * h omega_h, and b1' is projected after h is chosen); 4. writes the outputs; 5. advances z and b1
 * by forward Euler over dt and clips them to their boxes (z_max, b1_max; HQSYM_MAX_STATE when a
 * box is off), so update never commits a state it would itself reject. With stale_time > 0, a
 * measurement repeated bit for bit for stale_time is rejected (a stuck sensor). A rejected call
 * returns its own status, leaves the controller state (z, h, b1, the lifting memory)
 * bit-for-bit unchanged -- only the fault monitor changes -- and writes the safe output
 * documented at hqsym_fallback_t. Outputs and state are never NaN/Inf: a non-finite law output
 * rejects the step (HQSYM_ERR_NUMERIC), checked at run time for every input and parameter. What
 * `hqsym prove` shows on top (docs/runtime.md, Proof): no intermediate value of update is
 * NaN/Inf for any accepted input and every parameter set the rules accept (each law parameter
 * over its rule's whole interval), in double and in float32.
 *
 * Thrust and rate limits (off by default) clip the command AFTER the law: a clipped command is not
 * the paper's law and voids its stability certificate; out->limited reports when it happened.
 */
#ifndef HQSYM_RUNTIME_H
#define HQSYM_RUNTIME_H

#include <stdint.h>

#include "hqsym_layout.h"

#ifdef __cplusplus
extern "C" {
#endif

/** ABI version: bumped whenever a struct layout or a function signature changes. */
#define HQSYM_ABI_VERSION 3

#ifdef HQSYM_FLOAT32
typedef float hqsym_real;
/* the float32 build's symbols carry the precision (see the file comment) */
@PRECISION_DEFINES@
#else
typedef double hqsym_real;
#endif

/* ---- validation constants (documented bounds; beyond them an input is rejected) ---- */
/** |  |q| - 1 | and |  |qd| - 1 | allowed before normalisation [-]: a quaternion within it is
 * normalised and used (a message quantised to a few bits is off by more than 1 %); beyond it the
 * call is rejected. */
#define HQSYM_QUAT_NORM_TOL 0.1
/** Beyond this | |q| - 1 | (but within HQSYM_QUAT_NORM_TOL) an accepted call reports
 * HQSYM_LIMITED_QUAT in out->limited [-]: the estimator's quaternion is drifting. */
#define HQSYM_QUAT_NORM_WARN 0.01
/** Largest accepted dt [s]; a longer gap is a scheduler fault, not a control period. */
#define HQSYM_DT_MAX 1.0
/** Magnitude bounds per component: position [m], velocity [m/s], acceleration [m/s^2], jerk
 * [m/s^3], angular rate [rad/s]. They keep every intermediate finite in float32 too. */
#define HQSYM_MAX_POSITION 1.0e5
#define HQSYM_MAX_VELOCITY 1.0e3
#define HQSYM_MAX_ACCELERATION 1.0e3
#define HQSYM_MAX_JERK 1.0e4
#define HQSYM_MAX_RATE 1.0e3
/** Bound on |z_i| and |b1_i| in the stored state [m/s^2]: beyond it the state is corrupt. The
 * Euler step clips there when a box (z_max, b1_max) is off. */
#define HQSYM_MAX_STATE 1.0e6
/** Bounds on every law parameter (m [kg], g [m/s^2], the gains): [HQSYM_MIN_PARAM,
 * HQSYM_MAX_PARAM]; the upper one also bounds thrust_max [N] and rate_max [rad/s]. With the input
 * bounds above they keep every intermediate finite in float32 (1/k, 1/m, 1/L stay <= 1e6). */
#define HQSYM_MIN_PARAM 1.0e-6
#define HQSYM_MAX_PARAM 1.0e4
/** Upper bound on hold_time and stale_time [s]. */
#define HQSYM_MAX_HOLD_TIME 10.0
/** The law is undefined at |mu| = 0 (free fall) and c = -1 (thrust reversal); steps closer than
 * these [m/s^2] and [-] are rejected with HQSYM_ERR_SINGULAR. Near c = -1 the derivatives grow
 * like 1/(1 + c): 1e-4 bounds that amplification at 1e4 (about 0.8 deg from reversal), which
 * float32 still resolves. */
#define HQSYM_MU_MIN 1.0e-3
#define HQSYM_ONE_PLUS_C_MIN 1.0e-4

/** Status of every call that can fail. 0 is success; everything else is a rejection. */
typedef enum {
    HQSYM_OK = 0,
    HQSYM_ERR_NULL = 1,           /**< a NULL pointer argument */
    HQSYM_ERR_PARAM = 2,          /**< init: a parameter breaks its rule (see hqsym_init) */
    HQSYM_ERR_NOT_INITIALIZED = 3, /**< update on a controller without a successful init */
    HQSYM_ERR_DT = 4,             /**< dt not finite, <= 0 or > HQSYM_DT_MAX */
    HQSYM_ERR_SETPOINT = 5,       /**< a setpoint field not finite or beyond its bound */
    HQSYM_ERR_SETPOINT_QUAT = 6,  /**< |qd| not within HQSYM_QUAT_NORM_TOL of 1 (or zero) */
    HQSYM_ERR_MEASUREMENT = 7,    /**< a measurement field not finite or beyond its bound */
    HQSYM_ERR_MEASUREMENT_QUAT = 8, /**< |q| not within HQSYM_QUAT_NORM_TOL of 1 (or zero) */
    HQSYM_ERR_STATE = 9,          /**< controller state corrupted by the caller (h not +-1, ...) */
    HQSYM_ERR_SINGULAR = 10,      /**< |mu| or 1 + c below HQSYM_MU_MIN / HQSYM_ONE_PLUS_C_MIN */
    HQSYM_ERR_NUMERIC = 11,       /**< a law output or the next state was not finite */
    HQSYM_ERR_STALE = 12,         /**< the measurement repeated bit for bit for stale_time */
    HQSYM_N_STATUS = 13
} hqsym_status_t;

/** What the output holds after a rejected call. */
typedef enum {
    HQSYM_FALLBACK_NONE = 0,  /**< accepted call: the law's command */
    HQSYM_FALLBACK_HOLD = 1,  /**< rejected: the last accepted command, held while the hold timer
                                   is below params.hold_time */
    HQSYM_FALLBACK_LEVEL = 2  /**< rejected, no command to hold (or held too long): thrust
                                   fallback_thrust_ratio * m * g [N] and the rate command
                                   kq (e3 x b) [rad/s], b = R(q)^T e3, that levels the vehicle;
                                   beyond 90 deg of tilt its magnitude grows to 2 kq at upside
                                   down (about body x when exactly inverted), so it never
                                   vanishes there; zero when the measured q is unusable */
} hqsym_fallback_t;

/** Parameters: the law's parameters (the design's runtime vector order) and runtime options. */
typedef struct {
@LAW_PARAM_FIELDS@
    /* runtime options (not part of the paper's law) */
    hqsym_real thrust_max; /**< thrust limit [N]; 0 = off (default). Voids the certificate. */
    hqsym_real rate_max;   /**< per-axis body-rate limit [rad/s]; 0 = off (default). Voids it. */
    hqsym_real stale_time; /**< a measurement repeated bit for bit for this long is a stuck
                                sensor: HQSYM_ERR_STALE [s]; 0 = off (default: a noise-free
                                simulation at rest repeats legitimately). Firmware: 0.1. */
    hqsym_real hold_time;  /**< how long a rejected call holds the last command [s] (0.1) */
    hqsym_real fallback_thrust_ratio; /**< level fallback thrust / (m g) [-] (0.9) */
} hqsym_params_t;

/** Number of law parameters: the generated functions' params vector (HQSYM_N_P). */
#define HQSYM_N_LAW_PARAMS HQSYM_N_P

/** Reference at the current instant (Assumption 1). */
typedef struct {
    hqsym_real pd[3]; /**< position [m] */
    hqsym_real vd[3]; /**< velocity [m/s] */
    hqsym_real ad[3]; /**< acceleration [m/s^2] */
    hqsym_real jd[3]; /**< jerk [m/s^3] */
    hqsym_real qd[4]; /**< attitude, scalar first, |qd| = 1 within HQSYM_QUAT_NORM_TOL [-] */
    hqsym_real wd[3]; /**< attitude rate in the reference body frame [rad/s] */
} hqsym_setpoint_t;

/** Measured (estimated) vehicle state. q may come with either sign: it is lifted. */
typedef struct {
    hqsym_real p[3]; /**< position [m] */
    hqsym_real v[3]; /**< velocity [m/s] */
    hqsym_real q[4]; /**< attitude, scalar first, |q| = 1 within HQSYM_QUAT_NORM_TOL [-] */
} hqsym_measurement_t;

/** Controller state: what the law integrates and what lifting remembers. */
typedef struct {
    hqsym_real z[3];      /**< integral state [m/s^2] */
    hqsym_real h;         /**< logic variable, exactly +1 or -1 [-] */
    hqsym_real b1[3];     /**< disturbance estimate [m/s^2] */
    hqsym_real q_prev[4]; /**< last accepted (lifted, normalised) q [-] */
    hqsym_real qd_prev[4]; /**< last accepted (lifted, normalised) qd [-] */
    int32_t has_prev;     /**< 1 once a call was accepted (lifting memory valid) */
} hqsym_state_t;

/** Fault monitor: changes on every call; never feeds back into the law. */
typedef struct {
    uint32_t n_updates;        /**< calls to update */
    uint32_t n_accepted;       /**< accepted calls */
    uint32_t n_rejected;       /**< rejected calls */
    uint32_t n_jumps;          /**< jumps of h since reset */
    uint32_t rejection_streak; /**< consecutive rejected calls */
    uint32_t n_status[HQSYM_N_STATUS]; /**< calls per status */
    hqsym_status_t last_status; /**< status of the last call */
    hqsym_real hold_timer;     /**< time spent holding the last command [s] */
    hqsym_real last_T;         /**< last accepted thrust command [N] */
    hqsym_real last_omega[3];  /**< last accepted rate command [rad/s] */
    hqsym_real last_dt;        /**< last accepted dt [s] */
    hqsym_real stale_timer;    /**< time the measurement has repeated bit for bit [s] */
    hqsym_real last_meas[10];  /**< the last measurement as given (p, v, q), for stale_time */
} hqsym_monitor_t;

/** Everything the controller owns. Initialise with hqsym_init. */
typedef struct {
    uint32_t magic;          /**< set by a successful init */
    hqsym_params_t params;   /**< validated parameters */
    hqsym_real law_params[HQSYM_N_LAW_PARAMS]; /**< params in the generated layout */
    hqsym_state_t state;     /**< controller state */
    hqsym_monitor_t monitor; /**< fault monitor */
} hqsym_controller_t;

/** Bits of hqsym_output_t.limited. */
#define HQSYM_LIMITED_THRUST 1u
#define HQSYM_LIMITED_RATE 2u
#define HQSYM_LIMITED_Z 4u
#define HQSYM_LIMITED_B1 8u
#define HQSYM_LIMITED_QUAT 16u /**< a quaternion's norm was off by more than QUAT_NORM_WARN */

/** What update writes, accepted or not. */
typedef struct {
    hqsym_real T;        /**< thrust command [N] */
    hqsym_real omega[3]; /**< body-rate command [rad/s] */
    hqsym_real eta1;     /**< scalar part of q1 = q q0^-1 after lifting [-] (0 when rejected) */
    hqsym_real h;        /**< logic variable after this call [-] (0 when the state is corrupt) */
    hqsym_real zdot[3];  /**< integrator flow used for the Euler step [m/s^3] (0 when rejected) */
    hqsym_real b1dot[3]; /**< estimator flow used for the Euler step [m/s^3] (0 when rejected) */
    uint32_t jumped;     /**< 1 when this call jumped h */
    uint32_t jump_count; /**< jumps since reset */
    uint32_t limited;    /**< HQSYM_LIMITED_* bits active in this call */
    hqsym_fallback_t fallback; /**< what the command is (see hqsym_fallback_t) */
    hqsym_status_t status;     /**< same as the return value */
} hqsym_output_t;

/** The design's defaults: @DEFAULTS_DOC@. */
void hqsym_params_default(hqsym_params_t *params);

/** Validate params: the design's rules, generated from the same symbolic function Python uses
 * (hqsym_params_valid: every paper parameter in [HQSYM_MIN_PARAM, HQSYM_MAX_PARAM], delta < 1,
 * b_max < K, z_max 0 or Sat_K(z_max) > b_max, b1_max 0 or > b_max, the bounds of the design's
 * own parameters, Assumption 4 with the law's sup|ubar0|; thrust_max, rate_max in
 * [0, HQSYM_MAX_PARAM]; hold_time in [0, HQSYM_MAX_HOLD_TIME]; fallback ratio in [0, 2]; every
 * value finite by its bit pattern) and reset. On error the controller is left uninitialised. */
hqsym_status_t hqsym_init(hqsym_controller_t *self, const hqsym_params_t *params);

/** Validate params as hqsym_init does and swap them in, keeping the controller: z, h, b1, the
 * lifting memory and the whole fault monitor (hold and stale timers, counters) stay as they are;
 * only z and b1 are clipped to new boxes (z_max, b1_max) that shrank below them. A rejected set
 * (HQSYM_ERR_PARAM) changes nothing. For parameters changed in flight (a firmware's PARAM
 * write); HQSYM_ERR_NOT_INITIALIZED before a successful init. */
hqsym_status_t hqsym_set_params(hqsym_controller_t *self, const hqsym_params_t *params);

/** z = b1 = 0, h = +1, lifting memory and fault monitor cleared. Parameters are kept. */
hqsym_status_t hqsym_reset(hqsym_controller_t *self);

/** Set the logic variable (+1 or -1), e.g. for the paper's h(0) = -1 run. */
hqsym_status_t hqsym_set_logic(hqsym_controller_t *self, hqsym_real h);

/** One control step; dt [s] is the period until the next call. See the file comment. */
hqsym_status_t hqsym_update(hqsym_controller_t *self, const hqsym_setpoint_t *setpoint,
                            const hqsym_measurement_t *measurement, hqsym_real dt,
                            hqsym_output_t *out);

/** Entries of hqsym_law_eval's output. */
#define HQSYM_N_LAW_OUT 13

/** Stateless law (no validation, lifting, jump or integration): the generated entry with the
 * flat layouts of hqsym_layout.h; out[13] = T, omega[3], zdot[3], b1dot[3], eta1, mu_norm,
 * one_plus_c. Returns HQSYM_ERR_NULL for NULL pointers, else HQSYM_OK. */
hqsym_status_t hqsym_law_eval(const hqsym_real ref[19], const hqsym_real meas[10],
                              const hqsym_real state[7],
                              const hqsym_real params[HQSYM_N_LAW_PARAMS],
                              hqsym_real out[HQSYM_N_LAW_OUT]);

/** hqsym_law_eval over n rows in one call: ref[n][19], meas[n][10], state[n][7] row after row,
 * the same params, out[n][HQSYM_N_LAW_OUT]. Returns HQSYM_ERR_NULL for NULL pointers. */
hqsym_status_t hqsym_law_eval_batch(uint32_t n, const hqsym_real *ref, const hqsym_real *meas,
                                    const hqsym_real *state,
                                    const hqsym_real params[HQSYM_N_LAW_PARAMS],
                                    hqsym_real *out);

/** Static text of a status. */
const char *hqsym_status_str(hqsym_status_t status);

/** ABI version the library was built with (compare with HQSYM_ABI_VERSION). */
int hqsym_abi_version(void);

/** sizeof(hqsym_real) the library was built with (4 or 8). */
int hqsym_real_size(void);

/** sizeof of params, setpoint, measurement, state, monitor, controller, output (for bindings). */
void hqsym_struct_sizes(uint32_t sizes[7]);

#ifdef __cplusplus
}
#endif

#endif /* HQSYM_RUNTIME_H */
