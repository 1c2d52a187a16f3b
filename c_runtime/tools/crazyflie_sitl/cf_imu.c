/* The peers SITL's IMU (cf_imu.h). Licence: MIT (c_runtime/integrations/crazyflie/NOTICE.md). */
#include "cf_imu.h"

#include <math.h>
#include <string.h>

#define PI 3.14159265358979323846
#define RAD2DEG (180.0 / PI)

static uint64_t splitmix64(uint64_t *x) {
    uint64_t z = (*x += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

void cf_rng_seed(cf_rng_t *r, uint64_t seed, uint64_t stream) {
    uint64_t x = seed ^ (stream * 0xD1B54A32D192ED03ull);
    r->s = splitmix64(&x);
    if (r->s == 0) { /* xorshift's one forbidden state */
        r->s = 0x2545F4914F6CDD1Dull;
    }
    r->has_spare = 0;
    r->spare = 0.0;
}

static uint64_t next_u64(cf_rng_t *r) { /* xorshift64* */
    r->s ^= r->s >> 12;
    r->s ^= r->s << 25;
    r->s ^= r->s >> 27;
    return r->s * 0x2545F4914F6CDD1Dull;
}

static double uniform_open(cf_rng_t *r) { /* (0, 1): 53 bits, never 0 */
    return ((double)(next_u64(r) >> 11) + 0.5) / 9007199254740992.0;
}

double cf_rng_normal(cf_rng_t *r) {
    double u1, u2, rad;
    if (r->has_spare) {
        r->has_spare = 0;
        return r->spare;
    }
    u1 = uniform_open(r);
    u2 = uniform_open(r);
    rad = sqrt(-2.0 * log(u1));
    r->spare = rad * sin(2.0 * PI * u2);
    r->has_spare = 1;
    return rad * cos(2.0 * PI * u2);
}

double cf_gyro_reading(double true_dps, double bias_dps, double noise_dps, double range_dps,
                       int *clipped) {
    double raw = true_dps + bias_dps + noise_dps;
    if (raw > range_dps) {
        raw = range_dps;
        *clipped = 1;
    } else if (raw < -range_dps) {
        raw = -range_dps;
        *clipped = 1;
    }
    return raw - bias_dps; /* NaN stays NaN: neither comparison holds */
}

void cf_imu_init(cf_imu_t *imu, double gyro_range, const double bias[3], double noise,
                 int filter, uint64_t seed) {
    int i;
    memset(imu, 0, sizeof(*imu));
    imu->gyro_range = gyro_range;
    imu->gyro_noise = noise;
    imu->filter = filter;
    for (i = 0; i < 3; ++i) {
        imu->gyro_bias[i] = bias[i];
        lpf2pInit(&imu->gyro_lpf[i], CF_IMU_RATE_HZ, CF_IMU_GYRO_LPF_HZ);
        lpf2pInit(&imu->acc_lpf[i], CF_IMU_RATE_HZ, CF_IMU_ACC_LPF_HZ);
    }
    cf_rng_seed(&imu->rng, seed, 1u);
}

int cf_imu_sample(cf_imu_t *imu, const double w[3], const double f[3], double g, float gyro[3],
                  float acc[3], double gyro_raw[3]) {
    int i, clipped = 0;
    for (i = 0; i < 3; ++i) {
        /* draw every sample, noise or not, so a run's sequence does not depend on the std */
        const double n = cf_rng_normal(&imu->rng) * imu->gyro_noise * RAD2DEG;
        double a = f[i] / g; /* [G] */
        float rg, ra;
        gyro_raw[i] = cf_gyro_reading(w[i] * RAD2DEG, imu->gyro_bias[i], n, imu->gyro_range,
                                      &clipped);
        a = a > CF_IMU_ACC_RANGE_G ? CF_IMU_ACC_RANGE_G
            : a < -CF_IMU_ACC_RANGE_G ? -CF_IMU_ACC_RANGE_G
                                      : a;
        rg = (float)gyro_raw[i];
        ra = (float)a;
        if (!imu->filter) {
            gyro[i] = rg;
            acc[i] = ra;
        } else if (!imu->started) {
            gyro[i] = lpf2pReset(&imu->gyro_lpf[i], rg);
            acc[i] = lpf2pReset(&imu->acc_lpf[i], ra);
        } else {
            gyro[i] = lpf2pApply(&imu->gyro_lpf[i], rg);
            acc[i] = lpf2pApply(&imu->acc_lpf[i], ra);
        }
    }
    imu->started = 1;
    return clipped;
}
