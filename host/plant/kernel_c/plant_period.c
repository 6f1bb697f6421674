/* The plant's period with ideal sensors in one call (plant_kernel.h, sp_period): what
 * host/plant/plant.py's Plant.step does around the integrator step, in the same order and the
 * same arithmetic (rounding of sums aside):
 *   actuation.py  ChamberActuation.check (finite, clamp) and valve_step (first-order valves),
 *   plant.py      the chamber-to-force map, the integrator step (sp_step), the material frames,
 *   sensors.py    ConventionFrames.update and SensorSuite.read for ideal channels sampled every
 *                 step without latency: relative tip poses, base-frame gravity, the tip pose.
 * Units: Pa, m, rad, m/s^2. Matrices are row-major 3 x 3. */
#include "plant_kernel.h"

#include <math.h>
#include <string.h>

/* sensors.py STRAIGHT_SIN: below this |sin bend| a module is straight and keeps its twist */
static const double straight_sin = 1.0e-9;
static const double pi = 3.141592653589793;

/* host/reference/kinematics.py wrap_angle: (a + pi) mod 2 pi - pi with numpy's floored
 * remainder (the result takes the divisor's sign; an exact zero is +0). */
static double wrap_angle(double a)
{
    const double two_pi = 2.0 * pi;
    double r = fmod(a + pi, two_pi);
    if (r != 0.0) {
        if (r < 0.0) {
            r += two_pi;
        }
    } else {
        r = 0.0;
    }
    return r - pi;
}

size_t sp_period_work_doubles(const sp_plant *p)
{
    const size_t n_mod = (size_t)p->n_modules;
    /* clamped command, pressures after the step, step means (N, 3) each; sensor frames
     * (N + 1, 3, 3); the new twists (N + 1) */
    return 9 * n_mod + 9 * (n_mod + 1) + (n_mod + 1);
}

/* Check and clamp the commands into cmd; -2 - k for a non-finite command k, else 0. */
static int clamp_commands(sp_period *s, size_t count, double *cmd, int *clamped)
{
    *clamped = 0;
    for (size_t k = 0; k < count; ++k) {
        const double c = s->command[k];
        if (!isfinite(c)) {
            return -2 - (int)k;
        }
        double v = c < s->p_min_pa ? s->p_min_pa : c;
        v = v > s->p_max_pa ? s->p_max_pa : v;
        *clamped |= v != c;
        cmd[k] = v;
    }
    return 0;
}

/* The valves over one step: pressure after it (p1) and its mean (pmean) [Pa]. */
static void valve_step(const sp_period *s, size_t count, const double *cmd, double *p1,
                       double *pmean)
{
    for (size_t k = 0; k < count; ++k) {
        if (s->valve_instant) {
            p1[k] = cmd[k];
            pmean[k] = cmd[k];
        } else {
            const double diff = s->pressures[k] - cmd[k];
            p1[k] = cmd[k] + diff * s->valve_decay;
            pmean[k] = cmd[k] + diff * s->valve_mean;
        }
    }
}

/* p->f = force_map (pmean - bias) */
static void force_map(const sp_plant *p, const sp_period *s, size_t count, const double *pmean)
{
    const size_t n = (size_t)(p->n_modules * p->nm);
    for (size_t r = 0; r < n; ++r) {
        const double *row = s->force_map + r * count;
        double acc = 0.0;
        for (size_t k = 0; k < count; ++k) {
            acc += row[k] * (pmean[k] - s->p_bias_pa);
        }
        p->f[r] = acc;
    }
}

/* Material frame j of {S_0..S_N}: identity and the origin at the base, else module j's tip. */
static const double *material_rot(const sp_plant *p, const sp_period *s, size_t j)
{
    static const double eye[9] = {1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0};
    return j == 0 ? eye : p->rot + 9 * (size_t)s->tip_nodes[j - 1];
}

static const double *material_pos(const sp_plant *p, const sp_period *s, size_t j)
{
    static const double origin[3] = {0.0, 0.0, 0.0};
    return j == 0 ? origin : p->pos + 3 * (size_t)s->tip_nodes[j - 1];
}

/* ConventionFrames.update: the new twists psi (N + 1) from the material frames. */
static void update_twists(const sp_plant *p, const sp_period *s, double *psi)
{
    psi[0] = s->psi[0];
    for (size_t i = 1; i <= (size_t)p->n_modules; ++i) {
        const double *r0 = material_rot(p, s, i - 1), *r1 = material_rot(p, s, i);
        /* rel = r0^T r1: its third column's first two entries */
        const double a = r0[0] * r1[2] + r0[3] * r1[5] + r0[6] * r1[8];
        const double b = -(r0[1] * r1[2] + r0[4] * r1[5] + r0[7] * r1[8]);
        const double prev = s->psi[i];
        if (hypot(a, b) < straight_sin) {
            psi[i] = prev;
            continue;
        }
        const double d = wrap_angle(atan2(a, b) - prev);
        psi[i] = fabs(d) > pi / 2.0 ? prev + wrap_angle(d + pi) : prev + d;
    }
}

/* The sensor frames {S_0..S_N}: material frames, twisted by psi about z in the convention. */
static void sensor_frames(const sp_plant *p, const sp_period *s, const double *psi, double *srot)
{
    for (size_t j = 0; j <= (size_t)p->n_modules; ++j) {
        const double *m = material_rot(p, s, j);
        double *out = srot + 9 * j;
        if (!s->convention) {
            memcpy(out, m, 9 * sizeof(double));
            continue;
        }
        const double c = cos(psi[j]), sn = sin(psi[j]);
        for (size_t r = 0; r < 3; ++r) { /* m Rz(psi) */
            out[3 * r] = m[3 * r] * c + m[3 * r + 1] * sn;
            out[3 * r + 1] = m[3 * r + 1] * c - m[3 * r] * sn;
            out[3 * r + 2] = m[3 * r + 2];
        }
    }
}

/* out = a^T b (3 x 3) and out = a^T x (3) */
static void mat_t_mul(const double *a, const double *b, double *out)
{
    for (size_t r = 0; r < 3; ++r) {
        for (size_t c = 0; c < 3; ++c) {
            out[3 * r + c] = a[r] * b[c] + a[3 + r] * b[3 + c] + a[6 + r] * b[6 + c];
        }
    }
}

static void mat_t_vec(const double *a, const double *x, double *out)
{
    for (size_t r = 0; r < 3; ++r) {
        out[r] = a[r] * x[0] + a[3 + r] * x[1] + a[6 + r] * x[2];
    }
}

/* SensorSuite.read, ideal: relative poses, base-frame gravity, the tip pose. */
static void readings(const sp_plant *p, sp_period *s, const double *srot)
{
    const size_t n_mod = (size_t)p->n_modules;
    for (size_t i = 1; i <= n_mod; ++i) {
        const double *base = srot + 9 * (i - 1);
        const double *p0 = material_pos(p, s, i - 1), *p1 = material_pos(p, s, i);
        const double chord[3] = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]};
        mat_t_mul(base, srot + 9 * i, s->module_rot + 9 * (i - 1));
        mat_t_vec(base, chord, s->module_pos + 3 * (i - 1));
        mat_t_vec(base, p->gravity, s->imu_gravity + 3 * (i - 1));
    }
    memcpy(s->tip_rot, srot + 9 * n_mod, 9 * sizeof(double));
    memcpy(s->tip_pos, material_pos(p, s, n_mod), 3 * sizeof(double));
}

int sp_period_step(sp_plant *p, sp_period *s, double time_s)
{
    const size_t n_mod = (size_t)p->n_modules, count = 3 * n_mod;
    double *cmd = s->work, *p1 = cmd + count, *pmean = p1 + count;
    double *srot = pmean + count, *psi = srot + 9 * (n_mod + 1);
    int clamped = 0;
    int status = clamp_commands(s, count, cmd, &clamped);
    if (status != 0) {
        return status;
    }
    valve_step(s, count, cmd, p1, pmean);
    force_map(p, s, count, pmean);
    status = sp_step(p, time_s);
    if (status != 0) {
        return status;
    }
    memcpy(s->pressures, p1, count * sizeof(double));
    s->clamped = clamped;
    if (s->convention) {
        update_twists(p, s, psi);
        memcpy(s->psi, psi, (n_mod + 1) * sizeof(double));
    }
    sensor_frames(p, s, s->psi, srot);
    readings(p, s, srot);
    return 0;
}
