/*
 * The peers SITL's IMU: the Crazyflie 2.x's BMI088 as its driver delivers it to the stabilizer
 * (src/hal/src/sensors_bmi088_bmp3xx.c, sensorsTask), one sample per 1 kHz tick, and the small
 * deterministic random numbers the SITL's noise draws from. Licence: MIT
 * (c_runtime/integrations/crazyflie/NOTICE.md). No malloc, no global state: every generator and
 * filter lives in the caller's struct.
 *
 * The gyro, per axis [deg/s]:
 *   raw     = true body rate + sensor bias + white noise (one draw per sample);
 *   clipped = raw limited to +-range (the int16 full scale: 2000 deg/s, the driver's
 *             BMI088_GYRO_RANGE_2000_DPS; the vehicle's gyro_range);
 *   reading = clipped - calibration bias (the driver's gyroBias, found at rest before flight:
 *             here the sensor bias itself), so a rate beyond the range with bias -0.5 deg/s
 *             reads 2000.5;
 *   sensorData.gyro = the firmware's lpf2p (filter.c) of the reading, at 1000 Hz with the
 *             driver's GYRO_LPF_CUTOFF_FREQ = 80 Hz (filter on: the BMI088 driver; off: the
 *             raw reading, the SITL before this model).
 * The accelerometer, per axis [G]: the specific force in the body (every force but gravity:
 * the thrust, and a wind's or gust's push), clipped to +-24 G (BMI088_ACCEL_RANGE_24G), then the
 * firmware's lpf2p at ACCEL_LPF_CUTOFF_FREQ = 30 Hz (ACC_MODE_FLIGHT). Not modelled: the int16
 * quantisation (0.061 deg/s, 0.73 mG a step; the top code 32767 is 1999.94 deg/s), the
 * accelerometer's noise and bias, the alignment rotations (identity on the Crazyflie 2.x).
 * A non-finite true rate (a diverged body) reads NaN; the firmware's filter then outputs NaN
 * for three samples (its delay elements) and recovers.
 */
#ifndef CF_IMU_H
#define CF_IMU_H

#include <stdint.h>

#include "filter.h"

#define CF_IMU_RATE_HZ 1000.0f    /* the driver's SENSORS_READ_RATE_HZ */
#define CF_IMU_GYRO_LPF_HZ 80.0f  /* GYRO_LPF_CUTOFF_FREQ */
#define CF_IMU_ACC_LPF_HZ 30.0f   /* ACCEL_LPF_CUTOFF_FREQ */
#define CF_IMU_ACC_RANGE_G 24.0   /* SENSORS_BMI088_ACCEL_CFG */

/** xorshift64* with Box-Muller normals; one per noise source (seed, stream). */
typedef struct {
    uint64_t s;
    int has_spare;
    double spare;
} cf_rng_t;

/** Seeds r from (seed, stream) through splitmix64: distinct streams never share a sequence. */
void cf_rng_seed(cf_rng_t *r, uint64_t seed, uint64_t stream);
/** A standard normal draw [-]. */
double cf_rng_normal(cf_rng_t *r);

/** One gyro axis before the filter [deg/s]: clip(true + bias + noise, +-range) - bias; sets
 * *clipped when the clip acted. NaN in, NaN out. */
double cf_gyro_reading(double true_dps, double bias_dps, double noise_dps, double range_dps,
                       int *clipped);

typedef struct {
    double gyro_range;   /**< [deg/s] */
    double gyro_bias[3]; /**< sensor (and calibration) bias [deg/s] */
    double gyro_noise;   /**< white noise std per sample [rad/s] */
    int filter;          /**< 1: the driver's low-pass filters; 0: the raw readings */
    int started;         /**< 0 until the first sample, which sets the filters' steady state */
    lpf2pData gyro_lpf[3], acc_lpf[3];
    cf_rng_t rng;
} cf_imu_t;

/** range [deg/s], bias [deg/s], noise [rad/s], filter (1: the driver's lpf2p); the noise stream
 * seeded from seed. */
void cf_imu_init(cf_imu_t *imu, double gyro_range, const double bias[3], double noise,
                 int filter, uint64_t seed);

/** One 1 kHz sample from the true body rate w [rad/s] and the specific force f [m/s^2], both in
 * the body frame (FLU), g [m/s^2]: gyro [deg/s] and acc [G] as sensorData_t carries them, and
 * gyro_raw, the readings before the filter. Returns 1 when a gyro axis clipped. The first sample
 * starts the filters at rest on it (lpf2pReset: as if it had been held). */
int cf_imu_sample(cf_imu_t *imu, const double w[3], const double f[3], double g, float gyro[3],
                  float acc[3], double gyro_raw[3]);

#endif
