/* Lee geometric controller baseline; see lee.h. */
#include "lee.h"

#include "rotation.h"

#include <math.h>
#include <string.h>

#ifdef HQSYM_FLOAT32
#define L_SQRT sqrtf
#define L_R(x) x##f
#else
#define L_SQRT sqrt
#define L_R(x) x
#endif

typedef hqsym_real real;

static real dot3(const real *a, const real *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static void cross3(const real *a, const real *b, real *c) {
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

void hqsym_lee_params_default(hqsym_lee_params_t *p) {
    if (p == NULL) {
        return;
    }
    p->m = L_R(0.080);
    p->g = L_R(9.81);
    p->kx = L_R(3.0) * p->m;
    p->kv = L_R(5.0) * p->m;
    p->kR = L_R(3.0);
    p->kw = L_R(0.0006);
    p->J[0] = L_R(1.4e-5);
    p->J[1] = L_R(1.4e-5);
    p->J[2] = L_R(2.2e-5);
}

/* w_r = R^T Rd omega_d */
static void reference_rate(real R[3][3], real Rd[3][3], const real wd_body[3], real wr[3]) {
    real tmp[3];
    int i, k;
    for (i = 0; i < 3; ++i) {
        tmp[i] = Rd[i][0] * wd_body[0] + Rd[i][1] * wd_body[1] + Rd[i][2] * wd_body[2];
    }
    for (i = 0; i < 3; ++i) {
        wr[i] = 0;
        for (k = 0; k < 3; ++k) {
            wr[i] += R[k][i] * tmp[k];
        }
    }
}

/* shared by both variants: the desired frame Rd (columns b1d b2d b3d) and its rate, the thrust and
 * the attitude error into out, and the reference rate w_r = R^T Rd omega_d [rad/s] */
static hqsym_status_t lee_core(const hqsym_lee_params_t *p, const hqsym_setpoint_t *sp,
                               const hqsym_measurement_t *ms, real wr[3],
                               hqsym_lee_output_t *out) {
    real R[3][3], Rd[3][3], wd_body[3];
    real F[3], Fdot[3], b3[3], b3dot[3], b1c[3], b1cdot[3], c[3], cdot[3], t1[3], t2[3];
    real b2[3], b2dot[3], b1[3], b1dot[3], Rr[3][3], Rdcol[3][3], Rddot[3][3];
    real ep[3], ev[3], a[3], nF, nc, qn[4], n;
    real M[3][3];
    int i, j, k;
    n = L_SQRT(ms->q[0] * ms->q[0] + ms->q[1] * ms->q[1] + ms->q[2] * ms->q[2] +
               ms->q[3] * ms->q[3]);
    if (!(n > 0)) {
        return HQSYM_ERR_MEASUREMENT_QUAT;
    }
    for (i = 0; i < 4; ++i) {
        qn[i] = ms->q[i] / n;
    }
    hqsym_quat_rot(qn, R);
    hqsym_quat_rot(sp->qd, Rr);
    for (i = 0; i < 3; ++i) {
        ep[i] = ms->p[i] - sp->pd[i];
        ev[i] = ms->v[i] - sp->vd[i];
        /* desired thrust vector: -T R e3 = F = -kx ep - kv ev + m (ad - g e3) */
        F[i] = -p->kx * ep[i] - p->kv * ev[i] + p->m * sp->ad[i];
    }
    F[2] -= p->m * p->g;
    nF = L_SQRT(dot3(F, F));
    if (!(nF > 0)) {
        return HQSYM_ERR_SINGULAR;
    }
    out->T = 0;
    for (i = 0; i < 3; ++i) {
        b3[i] = -F[i] / nF;
        out->T -= F[i] * R[i][2];
    }
    if (out->T < 0) {
        out->T = 0;
    }
    /* jerk feed-forward (controller_lee.c): F' from the model's acceleration estimate */
    for (i = 0; i < 3; ++i) {
        a[i] = -out->T / p->m * R[i][2];
    }
    a[2] += p->g;
    for (i = 0; i < 3; ++i) {
        Fdot[i] = -p->kx * ev[i] - p->kv * (a[i] - sp->ad[i]) + p->m * sp->jd[i];
    }
    for (i = 0; i < 3; ++i) {
        b3dot[i] = -(Fdot[i] / nF - F[i] * dot3(F, Fdot) / (nF * nF * nF));
        b1c[i] = Rr[i][0];
    }
    /* b1c' = Rr (wd x e1) */
    t1[0] = 0;
    t1[1] = sp->wd[2];
    t1[2] = -sp->wd[1];
    for (i = 0; i < 3; ++i) {
        b1cdot[i] = Rr[i][0] * t1[0] + Rr[i][1] * t1[1] + Rr[i][2] * t1[2];
    }
    cross3(b3, b1c, c);
    cross3(b3dot, b1c, t1);
    cross3(b3, b1cdot, t2);
    for (i = 0; i < 3; ++i) {
        cdot[i] = t1[i] + t2[i];
    }
    nc = L_SQRT(dot3(c, c));
    if (!(nc > L_R(1e-6))) {
        return HQSYM_ERR_SINGULAR;
    }
    for (i = 0; i < 3; ++i) {
        b2[i] = c[i] / nc;
        b2dot[i] = cdot[i] / nc - c[i] * dot3(c, cdot) / (nc * nc * nc);
    }
    cross3(b2, b3, b1);
    cross3(b2dot, b3, t1);
    cross3(b2, b3dot, t2);
    for (i = 0; i < 3; ++i) {
        b1dot[i] = t1[i] + t2[i];
        Rdcol[0][i] = b1[i];
        Rdcol[1][i] = b2[i];
        Rdcol[2][i] = b3[i];
        Rddot[i][0] = b1dot[i];
        Rddot[i][1] = b2dot[i];
        Rddot[i][2] = b3dot[i];
    }
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            Rd[i][j] = Rdcol[j][i];
        }
    }
    /* omega_d = vee(Rd^T Rd') */
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            M[i][j] = 0;
            for (k = 0; k < 3; ++k) {
                M[i][j] += Rd[k][i] * Rddot[k][j];
            }
        }
    }
    wd_body[0] = (M[2][1] - M[1][2]) / 2;
    wd_body[1] = (M[0][2] - M[2][0]) / 2;
    wd_body[2] = (M[1][0] - M[0][1]) / 2;
    /* e_R = 1/2 vee(Rd^T R - R^T Rd) */
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            M[i][j] = 0;
            for (k = 0; k < 3; ++k) {
                M[i][j] += Rd[k][i] * R[k][j] - R[k][i] * Rd[k][j];
            }
        }
    }
    out->eR[0] = (M[2][1] - M[1][2]) / 4;
    out->eR[1] = (M[0][2] - M[2][0]) / 4;
    out->eR[2] = (M[1][0] - M[0][1]) / 4;
    reference_rate(R, Rd, wd_body, wr);
    return HQSYM_OK;
}

hqsym_status_t hqsym_lee_update_rate(const hqsym_lee_params_t *p, const hqsym_setpoint_t *sp,
                                     const hqsym_measurement_t *ms, hqsym_lee_output_t *out) {
    real wr[3];
    hqsym_status_t st;
    int i;
    if (p == NULL || sp == NULL || ms == NULL || out == NULL) {
        return HQSYM_ERR_NULL;
    }
    memset(out, 0, sizeof(*out));
    st = lee_core(p, sp, ms, wr, out);
    if (st != HQSYM_OK) {
        return st;
    }
    for (i = 0; i < 3; ++i) {
        out->omega[i] = wr[i] - p->kR * out->eR[i];
    }
    return HQSYM_OK;
}

hqsym_status_t hqsym_lee_update_torque(const hqsym_lee_params_t *p, const hqsym_setpoint_t *sp,
                                       const hqsym_measurement_t *ms, const hqsym_real w_meas[3],
                                       hqsym_lee_output_t *out) {
    real wr[3], Jw[3], wxJw[3];
    hqsym_status_t st;
    int i;
    if (p == NULL || sp == NULL || ms == NULL || w_meas == NULL || out == NULL) {
        return HQSYM_ERR_NULL;
    }
    memset(out, 0, sizeof(*out));
    st = lee_core(p, sp, ms, wr, out);
    if (st != HQSYM_OK) {
        return st;
    }
    for (i = 0; i < 3; ++i) {
        Jw[i] = p->J[i] * w_meas[i];
    }
    cross3(w_meas, Jw, wxJw);
    for (i = 0; i < 3; ++i) {
        out->torque[i] = -p->kR * out->eR[i] - p->kw * (w_meas[i] - wr[i]) + wxJw[i];
    }
    return HQSYM_OK;
}
