/* The paper's reference (docs/studies.md), shared by the SITL example and the host benchmark:
 * pd = [cos wt, sin wt, 0] [m], yaw psi = w t, w = 20 deg/s, with all derivatives. */
#ifndef HQSYM_PAPER_CIRCLE_H
#define HQSYM_PAPER_CIRCLE_H

#include <math.h>

#include "hqsym_runtime.h"

static void hqsym_paper_circle(double t, hqsym_setpoint_t *sp) {
    const double w = 20.0 * 3.14159265358979323846 / 180.0;
    const double c = cos(w * t);
    const double s = sin(w * t);
    sp->pd[0] = (hqsym_real)c;
    sp->pd[1] = (hqsym_real)s;
    sp->pd[2] = 0;
    sp->vd[0] = (hqsym_real)(-w * s);
    sp->vd[1] = (hqsym_real)(w * c);
    sp->vd[2] = 0;
    sp->ad[0] = (hqsym_real)(-w * w * c);
    sp->ad[1] = (hqsym_real)(-w * w * s);
    sp->ad[2] = 0;
    sp->jd[0] = (hqsym_real)(w * w * w * s);
    sp->jd[1] = (hqsym_real)(-w * w * w * c);
    sp->jd[2] = 0;
    sp->qd[0] = (hqsym_real)cos(w * t / 2);
    sp->qd[1] = 0;
    sp->qd[2] = 0;
    sp->qd[3] = (hqsym_real)sin(w * t / 2);
    sp->wd[0] = 0;
    sp->wd[1] = 0;
    sp->wd[2] = (hqsym_real)w;
}

#endif
