/*
 * The closed loop on a vehicle with real actuators (host tool, not part of the firmware
 * library): the hybrid runtime at the controller rate on a (noisy, delayed, faulty) estimate,
 * the body-rate loop of the Crazyflie adapter (tau = J kw (omega_cmd - w_gyro) + w_gyro x J
 * w_gyro, each axis of tau clipped to tau_max) on the gyro as the BMI088 driver delivers it
 * (true rate + bias + noise, clipped at +-range, the calibration's bias subtracted: with a
 * bias of -0.5 deg/s a saturated axis reads 2000.5 deg/s),
 * the firmware's motor chain and the rigid body of hqsym_vehicle.c at the stabilizer rate.
 *
 * Frames: the controller works in hqsym's (world e3 down, body FRD), the vehicle in the
 * firmware's (world z up, body FLU); both are related by M = diag(1, -1, -1) on every vector and
 * q_hq = [w, x, -y, -z] for the quaternion, as in the adapter.
 */
#include "hqsym_vehicle_sim.h"

#include <math.h>
#include <string.h>

typedef hqsym_real real;

static void flip(const double in[3], double out[3]) {
    out[0] = in[0];
    out[1] = -in[1];
    out[2] = -in[2];
}

static double clip(double x, double lim) {
    return x > lim ? lim : x < -lim ? -lim : x;
}

/* the adapter's torque clip; lim 0 = none */
static double clip_torque(double x, double lim) {
    return lim > 0 ? clip(x, lim) : x;
}

int hqsym_vehicle_run(hqsym_controller_t *ctl, const hqsym_vehicle_t *veh,
                      const hqsym_vehicle_loop_t *loop, const hqsym_real *setpoints,
                      const double *meas_noise, const uint8_t *faults, const double *gyro_noise,
                      const double *disturbance, const double x0[13], double *log) {
    hqsym_body_t s;
    hqsym_measurement_t ms, last;
    hqsym_measurement_t ring[HQSYM_VEHICLE_MAX_DELAY + 1]; /* past measurements */
    double f_set[4], acc[3], tau[3] = {0, 0, 0}, wg[3], lp[3] = {0, 0, 0};
    const int lead = loop->lead_motor_tau > 0 && loop->lead_ratio < 1;
    const double lead_a = lead ? (loop->dt * loop->every) /
                                     (loop->lead_ratio * loop->lead_motor_tau +
                                      loop->dt * loop->every)
                               : 1.0;
    const double lead_boost = lead ? 1.0 / loop->lead_ratio - 1.0 : 0.0;
    float thrust = 0, torque_cf[3] = {0, 0, 0};
    real dt_ctl;
    int32_t tick, k = 0;
    int i, saturated = 0, have_last = 0;
    if (ctl == NULL || veh == NULL || loop == NULL || setpoints == NULL || x0 == NULL ||
        log == NULL || loop->n_sim <= 0 || loop->every <= 0 || !(loop->dt > 0) ||
        loop->delay < 0 || loop->delay > HQSYM_VEHICLE_MAX_DELAY) {
        return -1;
    }
    dt_ctl = (real)(loop->dt * loop->every);
    memset(&s, 0, sizeof(s));
    flip(x0, s.p);
    flip(x0 + 3, s.v);
    s.q[0] = x0[6];
    s.q[1] = x0[7];
    s.q[2] = -x0[8];
    s.q[3] = -x0[9];
    flip(x0 + 10, s.w);
    for (i = 0; i < 4; ++i) {
        s.f[i] = veh->mass * veh->gravity / 4; /* flying before the scenario starts */
        f_set[i] = s.f[i];
    }
    flip(loop->b, acc);
    memset(&last, 0, sizeof(last));
    for (tick = 0; tick < loop->n_sim; ++tick) {
        if (tick % loop->every == 0) {
            hqsym_setpoint_t sp;
            hqsym_output_t out;
            double *row = log + (size_t)k * HQSYM_VEHICLE_LOG_WIDTH;
            double wm[3], Jw[3], n = 0;
            real x[10];
            int st, gyro_ok;
            const uint8_t fault = faults != NULL ? faults[k] : 0;
            memcpy(&sp, setpoints + (size_t)k * 19, sizeof(sp));
            /* the estimator: the true state in hqsym's frames, plus noise */
            x[0] = (real)s.p[0];
            x[1] = (real)-s.p[1];
            x[2] = (real)-s.p[2];
            x[3] = (real)s.v[0];
            x[4] = (real)-s.v[1];
            x[5] = (real)-s.v[2];
            x[6] = (real)s.q[0];
            x[7] = (real)s.q[1];
            x[8] = (real)-s.q[2];
            x[9] = (real)-s.q[3];
            if (meas_noise != NULL) {
                for (i = 0; i < 10; ++i) {
                    x[i] += (real)meas_noise[(size_t)k * 10 + (size_t)i];
                }
            }
            for (i = 6; i < 10; ++i) {
                n += (double)x[i] * (double)x[i];
            }
            n = sqrt(n);
            for (i = 6; i < 10; ++i) {
                x[i] = (real)(x[i] / n);
            }
            memcpy(&ms, x, sizeof(ms));
            /* the estimate delay: the measurement of `delay` ticks before (the first one until
               there is one that old); a slot is overwritten only after it was given */
            ring[k % (loop->delay + 1)] = ms;
            ms = k >= loop->delay ? ring[(k - loop->delay) % (loop->delay + 1)] : ring[0];
            if ((fault & HQSYM_FAULT_FROZEN) && have_last) {
                ms = last;
            }
            if (fault & HQSYM_FAULT_NAN_POSITION) {
                ms.p[0] = (real)NAN;
            }
            last = ms;
            have_last = 1;
            st = (int)hqsym_update(ctl, &sp, &ms, dt_ctl, &out);
            /* the body-rate loop on the gyro (hqsym's body frame): the raw reading, clipped to
               the range, then the calibration's bias subtracted (the BMI088 driver's order) */
            flip(s.w, wg);
            gyro_ok = 1;
            for (i = 0; i < 3; ++i) {
                double raw = wg[i] + loop->gyro_bias[i];
                if (gyro_noise != NULL) {
                    raw += gyro_noise[(size_t)k * 3 + (size_t)i];
                }
                /* the driver's reading, then the adapter's clamp to the range */
                wm[i] = clip(clip(raw, loop->gyro_range) - loop->gyro_bias[i], loop->gyro_range);
                gyro_ok = gyro_ok && isfinite(wm[i]);
                Jw[i] = loop->J_ctl[i] * wm[i];
            }
            if (gyro_ok) {
                tau[0] = loop->J_ctl[0] * loop->kw[0] * ((double)out.omega[0] - wm[0]) +
                         (wm[1] * Jw[2] - wm[2] * Jw[1]);
                tau[1] = loop->J_ctl[1] * loop->kw[1] * ((double)out.omega[1] - wm[1]) +
                         (wm[2] * Jw[0] - wm[0] * Jw[2]);
                tau[2] = loop->J_ctl[2] * loop->kw[2] * ((double)out.omega[2] - wm[2]) +
                         (wm[0] * Jw[1] - wm[1] * Jw[0]);
            } else { /* no rate loop without a gyro: coast, as the adapter */
                tau[0] = tau[1] = tau[2] = 0;
            }
            for (i = 0; i < 3; ++i) { /* as the adapter: clipped to what the motors produce */
                tau[i] = clip_torque(tau[i], loop->tau_max[i]);
                if (gyro_ok && lead) { /* the adapter's lead on the motors' lag, clipped again */
                    lp[i] += lead_a * (tau[i] - lp[i]);
                    tau[i] = clip_torque(tau[i] + lead_boost * (tau[i] - lp[i]),
                                         loop->tau_max[i]);
                }
            }
            thrust = (float)out.T;
            torque_cf[0] = (float)tau[0];
            torque_cf[1] = (float)-tau[1];
            torque_cf[2] = (float)-tau[2];
            saturated = hqsym_vehicle_motors(veh, thrust, torque_cf, f_set);
            row[0] = (double)tick * loop->dt;
            row[1] = s.p[0]; /* the true state */
            row[2] = -s.p[1];
            row[3] = -s.p[2];
            row[4] = s.v[0];
            row[5] = -s.v[1];
            row[6] = -s.v[2];
            row[7] = s.q[0];
            row[8] = s.q[1];
            row[9] = -s.q[2];
            row[10] = -s.q[3];
            row[11] = (double)out.T;
            for (i = 0; i < 3; ++i) {
                row[12 + i] = (double)out.omega[i];
                row[20 + i] = (double)ctl->state.z[i];
                row[23 + i] = (double)ctl->state.b1[i];
                row[26 + i] = wg[i];
                row[34 + i] = tau[i];
                row[37 + i] = isfinite(wm[i]) ? wm[i] : (double)NAN;
                row[40 + i] = (double)ms.p[i];
                row[43 + i] = (double)ms.v[i];
            }
            for (i = 0; i < 4; ++i) {
                row[46 + i] = (double)ms.q[i];
            }
            row[15] = (double)out.eta1;
            row[16] = (double)out.h;
            row[17] = (double)out.jump_count;
            row[18] = (double)st;
            row[19] = (double)out.fallback;
            for (i = 0; i < 4; ++i) {
                row[29 + i] = s.f[i];
            }
            row[33] = (double)saturated;
            ++k;
        }
        if (disturbance != NULL) { /* this tick's disturbance, hqsym's world -> the vehicle's */
            flip(disturbance + (size_t)tick * 3, acc);
        }
        hqsym_vehicle_step(veh, &s, f_set, acc, loop->dt);
    }
    return k;
}
