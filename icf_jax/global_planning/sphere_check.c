/* Validity of joint configurations and straight joint-space motions: a serial robot's collision
 * spheres against static primitives (compiled by native.py, called through ctypes).
 *
 * Kinematics follow MuJoCo's mj_kinematics for hinge and slide joints (the joint's angle is
 * q - qpos0, rotation about the joint's anchor); one joint per body at most. A state is valid when
 * every sphere keeps more than `margin` from every primitive: signed distance of the sphere's
 * centre (exact, per shape, from shapes.py's table) minus its radius. Two exact culls: a body whose
 * bounding sphere keeps more than the margin from a primitive skips its spheres for that primitive,
 * and the first offending sphere ends the check. A motion is checked as OMPL's
 * DiscreteMotionValidator does: the end state first, then the interior states at 1/nd steps by
 * bisection, nd = ceil(|q2 - q1| / segment). Row-major 3x3 rotations throughout.
 */
#include <math.h>
#include <stdlib.h>

typedef struct {
    int nbody;            /* robot bodies, parents before children */
    const int *parent;    /* (nbody) index of the parent in this list, -1 for the world */
    const double *pos;    /* (nbody, 3) body origin in the parent frame [m] */
    const double *rot;    /* (nbody, 9) parent-from-body rotation */
    const int *jtype;     /* (nbody) 0 fixed, 1 hinge, 2 slide */
    const int *jq;        /* (nbody) index of the joint's value in q; -1: held at qpos0 */
    const double *jpos;   /* (nbody, 3) joint anchor in the body frame [m] */
    const double *jaxis;  /* (nbody, 3) unit joint axis in the body frame */
    const double *jq0;    /* (nbody) qpos0 of the joint */
    const double *bcen;   /* (nbody, 3) the body's bounding-sphere centre, body frame [m] */
    const double *brad;   /* (nbody) its radius, sphere radii included [m] */
    const int *sfirst;    /* (nbody + 1) the body's spheres are sfirst[b] .. sfirst[b + 1] - 1 */
    const double *spos;   /* (nsphere, 3) sphere centres in their body's frame [m] */
    const double *srad;   /* (nsphere) radii [m] */
    int nobs;
    const int *otype;     /* (nobs) index into the shape table */
    const double *opos;   /* (nobs, 3) primitive centre, world frame [m] */
    const double *orot;   /* (nobs, 9) world-from-primitive rotation */
    const double *osize;  /* (nobs, 3) sizes, zero-padded [m] */
    const double *ohalf;  /* (nobs, 3) half sizes of the primitive's world-frame bounding box [m] */
    double margin;        /* clearance a valid state keeps [m] */
    int nq;               /* length of q */
    double segment;       /* longest joint-space step between checked states of a motion [rad] */
    long long checks;     /* states checked so far (incremented here) */
    double *frame;        /* (nbody, 12) work space: rotation (9) and origin (3) per body */
    double *work;         /* (2 * nq) work space for motions */
    int *queue;           /* (2 * max_segments) work space for the bisection */
    int max_segments;
    double *scen;         /* (nsphere, 3) work space: world sphere centres of the posed bodies */
} sc_model;

static inline double norm3(const double *v) { return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }
static inline double norm2(double a, double b) { return sqrt(a * a + b * b); }

/* Signed distance of a point p (primitive frame) to a primitive of sizes s; from shapes.py. */
static double shape_distance(int type, const double *p, const double *s) {
    switch (type) {
/* SHAPE_DISTANCES */
    }
    return -INFINITY; /* an unknown shape is refused in Python; never valid here */
}

/* out = a * b for row-major 3x3 matrices */
static inline void matmul3(const double *a, const double *b, double *out) {
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            out[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
}

static inline void matvec3(const double *a, const double *v, double *out) {
    for (int i = 0; i < 3; i++) out[i] = a[3 * i] * v[0] + a[3 * i + 1] * v[1] + a[3 * i + 2] * v[2];
}

/* Body b's world frame at q (frame[b] = rotation, then origin); its parent's must be set. */
static void body_frame(sc_model *m, const double *q, int b) {
    double *f = m->frame + 12 * b;
    double r[9], x[3];
    const double *pos = m->pos + 3 * b, *rot = m->rot + 9 * b;
    if (m->parent[b] < 0) {
        for (int i = 0; i < 9; i++) r[i] = rot[i];
        for (int i = 0; i < 3; i++) x[i] = pos[i];
    } else {
        const double *pf = m->frame + 12 * m->parent[b];
        matmul3(pf, rot, r);
        matvec3(pf, pos, x);
        for (int i = 0; i < 3; i++) x[i] += pf[9 + i];
    }
    int type = m->jtype[b];
    if (type != 0) {
        double value = (m->jq[b] >= 0 ? q[m->jq[b]] : m->jq0[b]) - m->jq0[b];
        const double *axis = m->jaxis + 3 * b;
        if (type == 1) { /* hinge: rotate about the anchor */
            double anchor[3], local[3], c = cos(value), s = sin(value), k = 1.0 - c;
            double ux = axis[0], uy = axis[1], uz = axis[2], rj[9], r2[9];
            matvec3(r, m->jpos + 3 * b, anchor);
            rj[0] = c + ux * ux * k;      rj[1] = ux * uy * k - uz * s; rj[2] = ux * uz * k + uy * s;
            rj[3] = uy * ux * k + uz * s; rj[4] = c + uy * uy * k;      rj[5] = uy * uz * k - ux * s;
            rj[6] = uz * ux * k - uy * s; rj[7] = uz * uy * k + ux * s; rj[8] = c + uz * uz * k;
            matmul3(r, rj, r2);
            for (int i = 0; i < 9; i++) r[i] = r2[i];
            matvec3(r, m->jpos + 3 * b, local);
            for (int i = 0; i < 3; i++) x[i] = x[i] + anchor[i] - local[i];
        } else { /* slide along the axis */
            double d[3];
            matvec3(r, axis, d);
            for (int i = 0; i < 3; i++) x[i] += d[i] * value;
        }
    }
    for (int i = 0; i < 9; i++) f[i] = r[i];
    for (int i = 0; i < 3; i++) f[9 + i] = x[i];
}

/* Every body's world frame at q. */
static void kinematics(sc_model *m, const double *q) {
    for (int b = 0; b < m->nbody; b++) body_frame(m, q, b);
}

/* Signed distance of world point c to primitive o. */
static inline double obstacle_distance(const sc_model *m, int o, const double *c) {
    const double *r = m->orot + 9 * o, *p = m->opos + 3 * o;
    double d[3] = {c[0] - p[0], c[1] - p[1], c[2] - p[2]}, local[3];
    for (int i = 0; i < 3; i++) local[i] = r[i] * d[0] + r[3 + i] * d[1] + r[6 + i] * d[2];
    return shape_distance(m->otype[o], local, m->osize + 3 * o);
}

/* Squared distance of world point c to primitive o's world bounding box: a lower bound of the
 * true distance, a few operations (the cull before the exact distance). */
static inline double box_gap2(const sc_model *m, int o, const double *c) {
    const double *p = m->opos + 3 * o, *h = m->ohalf + 3 * o;
    double g = 0.0;
    for (int i = 0; i < 3; i++) {
        double e = fabs(c[i] - p[i]) - h[i];
        if (e > 0.0) g += e * e;
    }
    return g;
}

static inline void world_point(const double *f, const double *local, double *out) {
    matvec3(f, local, out);
    for (int i = 0; i < 3; i++) out[i] += f[9 + i];
}

/* 1 if every sphere keeps more than the margin from every primitive at q. Bodies are posed
 * one at a time, parents first, so a collision skips the kinematics of the bodies after it; a
 * body's sphere centres are computed once, when the first primitive passes its cull. */
int sc_valid(sc_model *m, const double *q) {
    m->checks++;
    for (int b = 0; b < m->nbody; b++) {
        body_frame(m, q, b);
        int first = m->sfirst[b], last = m->sfirst[b + 1];
        if (first == last) continue;
        const double *f = m->frame + 12 * b;
        double centre[3];
        world_point(f, m->bcen + 3 * b, centre);
        double reach = m->brad[b] + m->margin;
        int posed = 0;
        for (int o = 0; o < m->nobs; o++) {
            if (box_gap2(m, o, centre) > reach * reach) continue;
            if (obstacle_distance(m, o, centre) > reach) continue;
            if (!posed) {
                for (int s = first; s < last; s++) world_point(f, m->spos + 3 * s, m->scen + 3 * s);
                posed = 1;
            }
            for (int s = first; s < last; s++) {
                const double *c = m->scen + 3 * s;
                double r = m->srad[s] + m->margin;
                if (box_gap2(m, o, c) > r * r) continue;
                if (obstacle_distance(m, o, c) <= r) return 0;
            }
        }
    }
    return 1;
}

/* sc_valid of k configurations (k, nq) into out (k); the number valid. */
int sc_valid_batch(sc_model *m, const double *qs, int k, int *out) {
    int count = 0;
    for (int i = 0; i < k; i++) count += out[i] = sc_valid(m, qs + (long)i * m->nq);
    return count;
}

/* Minimum over spheres and primitives of (signed distance - radius) at q [m]; inf without any. */
double sc_clearance(sc_model *m, const double *q) {
    m->checks++;
    kinematics(m, q);
    double best = INFINITY;
    for (int b = 0; b < m->nbody; b++) {
        const double *f = m->frame + 12 * b;
        for (int s = m->sfirst[b]; s < m->sfirst[b + 1]; s++) {
            double c[3];
            world_point(f, m->spos + 3 * s, c);
            for (int o = 0; o < m->nobs; o++) {
                double d = obstacle_distance(m, o, c) - m->srad[s];
                if (d < best) best = d;
            }
        }
    }
    return best;
}

/* sc_clearance of k configurations (k, nq) into out (k). */
void sc_clearance_batch(sc_model *m, const double *qs, int k, double *out) {
    for (int i = 0; i < k; i++) out[i] = sc_clearance(m, qs + (long)i * m->nq);
}

/* World centres (nsphere, 3) of every sphere at q. */
void sc_sphere_centres(sc_model *m, const double *q, double *out) {
    kinematics(m, q);
    for (int b = 0; b < m->nbody; b++)
        for (int s = m->sfirst[b]; s < m->sfirst[b + 1]; s++) world_point(m->frame + 12 * b, m->spos + 3 * s, out + 3 * s);
}

/* The number of segments OMPL's RealVectorStateSpace::validSegmentCount gives q1 -> q2. */
int sc_segments(const sc_model *m, const double *q1, const double *q2) {
    double d = 0.0;
    for (int i = 0; i < m->nq; i++) d += (q2[i] - q1[i]) * (q2[i] - q1[i]);
    return (int)ceil(sqrt(d) / m->segment);
}

/* 1 if the straight motion q1 -> q2 is valid (q1 is assumed valid, as OMPL does); the end state
 * first, then the interior states by bisection. -1 if it needs more segments than the work space. */
int sc_motion(sc_model *m, const double *q1, const double *q2) {
    if (!sc_valid(m, q2)) return 0;
    int nd = sc_segments(m, q1, q2);
    if (nd < 2) return 1;
    if (nd > m->max_segments) return -1;
    int head = 0, tail = 0, cap = 2 * m->max_segments;
    double *test = m->work;
    m->queue[tail++] = 1;
    m->queue[tail++] = nd - 1;
    while (head != tail) {
        int lo = m->queue[head], hi = m->queue[head + 1], mid = (lo + hi) / 2;
        head = (head + 2) % cap;
        double t = (double)mid / (double)nd;
        for (int i = 0; i < m->nq; i++) test[i] = q1[i] + (q2[i] - q1[i]) * t;
        if (!sc_valid(m, test)) return 0;
        if (lo < mid) { m->queue[tail] = lo; m->queue[tail + 1] = mid - 1; tail = (tail + 2) % cap; }
        if (hi > mid) { m->queue[tail] = mid + 1; m->queue[tail + 1] = hi; tail = (tail + 2) % cap; }
    }
    return 1;
}
