/* The laws' compiled kernels (issue 12), each the C twin of numpy code that stays the readable
 * version and the fallback (fblin_ros.laws.compiled):
 *
 * - ComputedTorqueKernel: the computed-torque cycle, the twin of fblin_ros.laws.computed_torque;
 * - UnicycleKernel: the unicycle's DFL law and its predictive hold, the twin of
 *   fblin_ros.laws.unicycle's float code;
 * - PlanarUAVKernel: the planar UAV's snap law and its predictive hold, the twin of
 *   fblin_ros.laws.planar_uav's float code;
 * - hold_residual, hold_blend: the predictive hold's per-state arithmetic, the twins of
 *   fblin_ros.laws.hold's numpy lines, bit for bit (built with -ffp-contract=off: no fused
 *   multiply-adds, numpy's rounding). Every call holds the GIL: a kernel's workspace is never
 *   used by two threads at once.
 *
 * The computed-torque cycle:
 *
 * What one state costs the law on a 7-DOF arm from Python is numpy's and pinocchio's per-call
 * overhead, not the arithmetic (the cycle's breakdown in `make bench`): this module does the
 * whole cycle — the JointSinusoid reference, the error (wrapped on continuous joints), (10),
 * the recursive Newton–Euler pass of (7) with the URDF's damping and Coulomb friction, and the
 * saturation check — in one call. Its readable twin is the numpy code of computed_torque.py
 * and pinocchio's rnea; the tests hold the two equal to round-off on every supported URDF.
 *
 * Supported joints: revolute (any axis), continuous (any axis; the angle itself, not
 * pinocchio's (cos, sin)), prismatic (any axis), and mimic joints of those (a body moved by
 * scaling * q + offset of another joint's coordinate, its torque reflected onto it).
 *
 * Conventions are pinocchio's: body j's frame is placed on its parent's by the joint placement
 * (R_pl, p_pl) times the joint's motion; spatial vectors are (linear, angular) in the body's
 * own frame; the acceleration of the world is -g; inertias are (mass, centre of mass, the
 * rotational inertia about the centre of mass) in the body frame.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define TWO_PI 6.283185307179586 /* 2.0 * np.pi, what wrap_to_pi uses */
#define PI 3.141592653589793

typedef struct {
    PyObject_HEAD
    int n;  /* coordinates */
    int nb; /* bodies: one per coordinate, plus one per mimic joint */
    /* the chain, per body */
    int *parent;   /* parent body, -1 for the world */
    int *prismatic;
    int *coord;    /* the coordinate that moves it, by scale * q + shift */
    double *scale, *shift;
    double *axis;  /* n x 3, unit */
    double *Rpl;   /* n x 9, row-major */
    double *ppl;   /* n x 3 */
    double *mass;  /* n */
    double *com;   /* n x 3 */
    double *Ic;    /* n x 9 */
    double *armature, *damping, *coulomb; /* n each, per coordinate */
    double friction_width;
    int dissipative, coulombic;
    double g[3];
    /* the law */
    double *kp, *kd, *limit;
    int limited;
    unsigned char *wrap;
    int wrapping;
    /* the sinusoid reference: rows x n scaled, n offset, w, phase; rows 0 = none */
    int rows;
    double *scaled, *offset, *w, *phase;
    /* the closed loop's flow over the hold's horizon: e^{A h}, ∫ e^{A s} ds (2n x 2n each) */
    double *flow;
    /* workspace */
    double *R, *p, *v, *a, *f, *acc;
    /* the shapes of the outputs */
    PyObject *shape_n, *shape_2n, *shape_ref;
    /* bumped by every setter: an armed command lane is for one version (lane_arm) */
    unsigned long version;
    struct Lane *lane; /* the computed-torque node's steady state, NULL until lane_setup */
} Kernel;

/* numpy.empty, numpy.ascontiguousarray and {"dtype": "float64"}: set at the module's import */
static PyObject *np_empty, *np_contiguous, *as_float;

/* ---- small 3-vector helpers ------------------------------------------------------------- */
static inline void cross(const double *a, const double *b, double *out) {
    double x = a[1] * b[2] - a[2] * b[1];
    double y = a[2] * b[0] - a[0] * b[2];
    double z = a[0] * b[1] - a[1] * b[0];
    out[0] = x; out[1] = y; out[2] = z;
}
static inline void matvec(const double *R, const double *x, double *out) {
    for (int r = 0; r < 3; r++)
        out[r] = R[3 * r] * x[0] + R[3 * r + 1] * x[1] + R[3 * r + 2] * x[2];
}
static inline void matTvec(const double *R, const double *x, double *out) {
    for (int c = 0; c < 3; c++) out[c] = R[c] * x[0] + R[3 + c] * x[1] + R[6 + c] * x[2];
}

/* ---- the recursive Newton–Euler algorithm: tau = M(q) qdd + C(q, qd) qd + N(q) ----------- */
static void rnea(Kernel *k, const double *q, const double *qd, const double *qdd, double *tau) {
    const int nb = k->nb;
    for (int j = 0; j < nb; j++) {
        const int c = k->coord[j];
        const double sc = k->scale[j];
        const double qj = sc * q[c] + k->shift[j], qdj = sc * qd[c], qddj = sc * qdd[c];
        const double *ax = k->axis + 3 * j, *Rp = k->Rpl + 9 * j, *pp = k->ppl + 3 * j;
        double *R = k->R + 9 * j, *p = k->p + 3 * j;
        double *v = k->v + 6 * j, *a = k->a + 6 * j, *f = k->f + 6 * j;
        /* the placement of body j on its parent: (R_pl, p_pl) times the joint's motion */
        if (k->prismatic[j]) {
            memcpy(R, Rp, 9 * sizeof(double));
            double d[3] = {ax[0] * qj, ax[1] * qj, ax[2] * qj}, Rd[3];
            matvec(Rp, d, Rd);
            p[0] = pp[0] + Rd[0]; p[1] = pp[1] + Rd[1]; p[2] = pp[2] + Rd[2];
        } else {
            double s = sin(qj), co = cos(qj), t = 1.0 - co;
            double x = ax[0], y = ax[1], z = ax[2];
            double Rj[9] = {co + t * x * x, t * x * y - s * z, t * x * z + s * y,
                            t * x * y + s * z, co + t * y * y, t * y * z - s * x,
                            t * x * z - s * y, t * y * z + s * x, co + t * z * z};
            for (int r = 0; r < 3; r++)
                for (int col = 0; col < 3; col++)
                    R[3 * r + col] = Rp[3 * r] * Rj[col] + Rp[3 * r + 1] * Rj[3 + col]
                                     + Rp[3 * r + 2] * Rj[6 + col];
            p[0] = pp[0]; p[1] = pp[1]; p[2] = pp[2];
        }
        /* the parent's velocity and acceleration in body j's frame (actInv) */
        const int par = k->parent[j];
        if (par < 0) {
            memset(v, 0, 6 * sizeof(double));
            double mg[3] = {-k->g[0], -k->g[1], -k->g[2]};
            matTvec(R, mg, a);
            a[3] = a[4] = a[5] = 0.0;
        } else {
            const double *vp = k->v + 6 * par, *ap = k->a + 6 * par;
            double tmp[3], pw[3];
            cross(p, vp + 3, pw);
            tmp[0] = vp[0] - pw[0]; tmp[1] = vp[1] - pw[1]; tmp[2] = vp[2] - pw[2];
            matTvec(R, tmp, v);
            matTvec(R, vp + 3, v + 3);
            cross(p, ap + 3, pw);
            tmp[0] = ap[0] - pw[0]; tmp[1] = ap[1] - pw[1]; tmp[2] = ap[2] - pw[2];
            matTvec(R, tmp, a);
            matTvec(R, ap + 3, a + 3);
        }
        /* + S qd, + S qdd + v × (S qd) */
        double Sv[3] = {ax[0] * qdj, ax[1] * qdj, ax[2] * qdj}, cr[3];
        if (k->prismatic[j]) {
            cross(v + 3, Sv, cr); /* the parent's angular velocity: (S qd) × (S qd) = 0 */
            for (int i = 0; i < 3; i++) {
                v[i] += Sv[i];
                a[i] += ax[i] * qddj + cr[i];
            }
        } else {
            double cl[3];
            cross(v, Sv, cl);
            cross(v + 3, Sv, cr);
            for (int i = 0; i < 3; i++) {
                v[3 + i] += Sv[i];
                a[i] += cl[i];
                a[3 + i] += ax[i] * qddj + cr[i];
            }
        }
        /* f = I a + v ×* (I v), I v = (m (v − c × ω), I_c ω + c × (m (v − c × ω))) */
        const double m = k->mass[j], *cm = k->com + 3 * j, *Ic = k->Ic + 9 * j;
        double t3[3], Ivl[3], Iva[3], Ial[3], Iaa[3];
        cross(cm, v + 3, t3);
        for (int i = 0; i < 3; i++) Ivl[i] = m * (v[i] - t3[i]);
        matvec(Ic, v + 3, Iva);
        cross(cm, Ivl, t3);
        for (int i = 0; i < 3; i++) Iva[i] += t3[i];
        cross(cm, a + 3, t3);
        for (int i = 0; i < 3; i++) Ial[i] = m * (a[i] - t3[i]);
        matvec(Ic, a + 3, Iaa);
        cross(cm, Ial, t3);
        for (int i = 0; i < 3; i++) Iaa[i] += t3[i];
        double w_l[3], w_a[3], v_l[3];
        cross(v + 3, Ivl, w_l);
        cross(v + 3, Iva, w_a);
        cross(v, Ivl, v_l);
        for (int i = 0; i < 3; i++) {
            f[i] = Ial[i] + w_l[i];
            f[3 + i] = Iaa[i] + w_a[i] + v_l[i];
        }
    }
    for (int i = 0; i < k->n; i++) tau[i] = k->armature[i] * qdd[i];
    for (int j = nb - 1; j >= 0; j--) {
        const double *ax = k->axis + 3 * j, *f = k->f + 6 * j;
        const double *fs = k->prismatic[j] ? f : f + 3;
        /* S^T f, onto the coordinate (times the mimic's scale: its virtual work) */
        tau[k->coord[j]] += k->scale[j] * (ax[0] * fs[0] + ax[1] * fs[1] + ax[2] * fs[2]);
        const int par = k->parent[j];
        if (par >= 0) { /* the parent takes body j's force (act) */
            const double *R = k->R + 9 * j, *p = k->p + 3 * j;
            double *fp = k->f + 6 * par, l[3], an[3], pl[3];
            matvec(R, f, l);
            matvec(R, f + 3, an);
            cross(p, l, pl);
            for (int i = 0; i < 3; i++) {
                fp[i] += l[i];
                fp[3 + i] += an[i] + pl[i];
            }
        }
    }
}

/* + D qd + F tanh(qd / w): the model's dissipation, what ManipulatorModel.inverse_dynamics adds */
static inline void dissipate(Kernel *k, const double *qd, double *tau) {
    if (k->coulombic)
        for (int i = 0; i < k->n; i++)
            tau[i] += k->coulomb[i] * tanh(qd[i] / k->friction_width);
    if (k->dissipative)
        for (int i = 0; i < k->n; i++) tau[i] += k->damping[i] * qd[i];
}

/* Python's float % (numpy's remainder), then (−π, π]: wrap_to_pi */
static inline double wrap_to_pi(double angle) {
    double w = fmod(angle, TWO_PI);
    if (w != 0.0) {
        if (w < 0.0) w += TWO_PI;
    } else {
        w = 0.0;
    }
    return w > PI ? w - TWO_PI : w;
}

/* Python's float % (numpy's remainder) */
static inline double py_mod(double a, double b) {
    double mod = fmod(a, b);
    if (mod != 0.0) {
        if ((b < 0.0) != (mod < 0.0)) mod += b;
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

/* the predictive hold's model correction after a state, into r (m values): r = wrap(x − x_prev)
 * / dt − rate with the `angles` states wrapped into [−π, π), then d + c (r − d) (r itself for d
 * NULL) — Hold._observe's numpy lines, in numpy's rounding (hold_residual, lane_step) */
static void residual_into(Py_ssize_t m, const double *x, const double *xp, const double *rate,
                          double dt, double c, const double *d, const int *angles, int n_angles,
                          double *r) {
    for (Py_ssize_t i = 0; i < m; i++) r[i] = x[i] - xp[i];
    for (int j = 0; j < n_angles; j++) r[angles[j]] = py_mod(r[angles[j]] + PI, 2.0 * PI) - PI;
    for (Py_ssize_t i = 0; i < m; i++) {
        double v = r[i] / dt;
        v -= rate[i];
        if (d) {
            v -= d[i]; /* d + c (r − d), as numpy rounds it */
            v = d[i] + c * v;
        }
        r[i] = v;
    }
}

/* u0 + b (u − u0) into r (m values): the command at the hold's instant (hold_blend, lane_step) */
static void blend_into(Py_ssize_t m, const double *u0, const double *u, double b, double *r) {
    for (Py_ssize_t i = 0; i < m; i++) r[i] = u0[i] + b * (u[i] - u0[i]);
}

/* u clipped into the effort limits, in place: a new list of the clipped joints, or None (a
 * new reference either way; NULL on an allocation failure) */
static PyObject *saturate(Kernel *k, double *u) {
    if (k->limited)
        for (int i = 0; i < k->n; i++)
            if (u[i] > k->limit[i] || u[i] < -k->limit[i]) { /* the rare case */
                PyObject *joints = PyList_New(0);
                for (int j = i; joints && j < k->n; j++) {
                    const double lim = k->limit[j];
                    if (u[j] > lim || u[j] < -lim) {
                        u[j] = u[j] > lim ? lim : -lim;
                        PyObject *index = PyLong_FromLong(j);
                        if (!index || PyList_Append(joints, index) != 0) Py_CLEAR(joints);
                        Py_XDECREF(index);
                    }
                }
                return joints;
            }
    Py_RETURN_NONE;
}

/* (10) on the error z, then (7) at x: u = M(q) v + C q̇ + N + D q̇ (+ F σ) */
static void law_on_error(Kernel *k, const double *x, const double *z, const double *ref2,
                         double *u) {
    const int n = k->n;
    double *acc = k->acc;
    for (int i = 0; i < n; i++) {
        acc[i] = ref2[i] - k->kp[i] * z[i];
        acc[i] -= k->kd[i] * z[n + i];
    }
    rnea(k, x, x + n, acc, u);
    dissipate(k, x + n, u);
}

/* the error z = (q − q_d, q̇ − q̇_d), wrapped where the joint is continuous */
static void error_of(Kernel *k, const double *x, const double *ref, double *z) {
    const int n = k->n;
    for (int i = 0; i < 2 * n; i++) z[i] = x[i] - ref[i];
    if (k->wrapping)
        for (int i = 0; i < n; i++)
            if (k->wrap[i]) z[i] = wrap_to_pi(z[i]);
}

static void sinusoid(Kernel *k, double t, double *out) {
    const int n = k->n;
    for (int i = 0; i < n; i++) {
        double arg = k->w[i] * t + k->phase[i];
        double s = sin(arg), c = cos(arg);
        double cyc[4] = {s, c, -s, -c};
        for (int r = 0; r < k->rows; r++) out[r * n + i] = k->scaled[r * n + i] * cyc[r & 3];
        out[i] += k->offset[i];
    }
}

/* the sinusoid at t, the error and the law at x: Kernel_cycle's arithmetic */
static void cycle_into(Kernel *k, double t, const double *x, double *ref, double *z, double *u) {
    sinusoid(k, t, ref);
    error_of(k, x, ref, z);
    law_on_error(k, x, z, ref + 2 * k->n, u);
}

/* z_h = Phi z + Gamma d (d NULL: no correction), x_h = z_h + ref[:2n], and the law there:
 * Kernel_flow_held's arithmetic */
static void flow_into(Kernel *k, const double *z, const double *d, const double *ref,
                      double *zh, double *x, double *u) {
    const int n = k->n, m = 2 * n;
    const double *Phi = k->flow, *Gamma = k->flow + m * m;
    for (int r = 0; r < m; r++) {
        double acc = 0.0;
        for (int c = 0; c < m; c++) acc += Phi[r * m + c] * z[c];
        if (d)
            for (int c = 0; c < m; c++) acc += Gamma[r * m + c] * d[c];
        zh[r] = acc;
        x[r] = acc + ref[r];
    }
    law_on_error(k, x, zh, ref + 2 * n, u);
}

/* ---- buffers ------------------------------------------------------------------------------- */
/* A C-contiguous float64 view of obj with `need` values (at least that many, in rows of `cols`
 * when cols > 0; any number >= need when cols < 0), or
 * -1 with an exception; `*hold` keeps a converted copy alive (release with release()). */
static int view_of(PyObject *obj, Py_buffer *view, PyObject **hold, Py_ssize_t need,
                   Py_ssize_t cols, const char *what) {
    *hold = NULL;
    const int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT;
    int ok = PyObject_GetBuffer(obj, view, flags) == 0;
    if (ok && (view->itemsize != 8 || !view->format || strcmp(view->format, "d") != 0)) {
        PyBuffer_Release(view);
        ok = 0;
    }
    if (!ok) { /* a list, another dtype, a strided view: numpy makes it contiguous float64 */
        PyErr_Clear();
        PyObject *args = PyTuple_Pack(1, obj);
        *hold = args ? PyObject_Call(np_contiguous, args, as_float) : NULL;
        Py_XDECREF(args);
        if (!*hold) return -1;
        if (PyObject_GetBuffer(*hold, view, flags) != 0) {
            Py_CLEAR(*hold);
            return -1;
        }
    }
    if (view->len / 8 < need || (cols > 0 && (view->ndim != 2 || view->shape[1] != cols)) ||
        (cols == 0 && view->len / 8 != need)) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd values%s, got %zd", what, need,
                     cols > 0 ? " or more, in rows of one value per joint" : "", view->len / 8);
        PyBuffer_Release(view);
        Py_CLEAR(*hold);
        return -1;
    }
    return 0;
}
static void release(Py_buffer *view, PyObject *hold) {
    PyBuffer_Release(view);
    Py_XDECREF(hold);
}

/* a new float64 array of `shape` and a pointer to its data */
static PyObject *new_array(PyObject *shape, double **data) {
    PyObject *arr = PyObject_CallOneArg(np_empty, shape);
    if (!arr) return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(arr, &view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) != 0) {
        Py_DECREF(arr);
        return NULL;
    }
    *data = (double *)view.buf; /* the array owns its data and outlives the view */
    PyBuffer_Release(&view);
    return arr;
}

/* ---- the type ------------------------------------------------------------------------------ */
static void lane_free(struct Lane *lane);

static void Kernel_dealloc(Kernel *k) {
    PyMem_Free(k->parent); /* and prismatic and coord, in the same block */
    PyMem_Free(k->axis);   /* and every other float array */
    PyMem_Free(k->wrap);
    PyMem_Free(k->scaled);
    PyMem_Free(k->flow);
    lane_free(k->lane);
    Py_XDECREF(k->shape_n);
    Py_XDECREF(k->shape_2n);
    Py_XDECREF(k->shape_ref);
    Py_TYPE(k)->tp_free((PyObject *)k);
}

/* copy `count` float64 values of obj into dst (any buffer, converted by numpy if need be) */
static int copy_values(PyObject *obj, double *dst, Py_ssize_t count, const char *what) {
    Py_buffer view;
    PyObject *hold;
    if (view_of(obj, &view, &hold, count, 0, what) != 0) return -1;
    memcpy(dst, view.buf, count * sizeof(double));
    release(&view, hold);
    return 0;
}

/* Kernel(n, parent, prismatic, coordinate, scaling, offset, axis, rotation, translation, mass,
 *        com, inertia, armature, damping, coulomb, friction_width, gravity): per body (in
 * topological order) its parent (-1: the world), whether it slides, the coordinate moving it by
 * scaling * q + offset (1, 0 but for a mimic joint), its joint axis, joint placement and
 * inertia; per coordinate the armature, damping and Coulomb friction */
static PyObject *Kernel_new(PyTypeObject *type, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"n", "parent", "prismatic", "coordinate", "scaling", "offset",
                             "axis", "rotation", "translation", "mass", "com", "inertia",
                             "armature", "damping", "coulomb", "friction_width", "gravity", NULL};
    PyObject *parent, *prismatic, *coord, *scale, *shift, *axis, *rot, *tr, *mass, *com, *inertia,
        *arm, *damp, *coul, *g;
    Py_ssize_t n;
    double width;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "nOOOOOOOOOOOOOOdO", kwlist, &n, &parent,
                                     &prismatic, &coord, &scale, &shift, &axis, &rot, &tr, &mass,
                                     &com, &inertia, &arm, &damp, &coul, &width, &g))
        return NULL;
    Py_ssize_t nb = PySequence_Size(parent);
    if (n <= 0 || nb < n || PySequence_Size(prismatic) != nb || PySequence_Size(coord) != nb) {
        PyErr_Format(PyExc_ValueError, "need n > 0 coordinates and parent, prismatic and "
                     "coordinate for each of >= n bodies (n = %zd, %zd bodies)", n, nb);
        return NULL;
    }
    if (!(width > 0.0) || !isfinite(width)) {
        PyErr_SetString(PyExc_ValueError, "friction_width must be > 0");
        return NULL;
    }
    Kernel *k = (Kernel *)type->tp_alloc(type, 0);
    if (!k) return NULL;
    k->n = (int)n;
    k->nb = (int)nb;
    k->shape_n = PyLong_FromSsize_t(n);
    k->shape_2n = PyLong_FromSsize_t(2 * n);
    k->parent = PyMem_Calloc(3 * nb, sizeof(int));
    /* every float array in one block. Per body: the chain (axis 3, Rpl 9, ppl 3, mass 1, com 3,
     * Ic 9, scale 1, shift 1) and the workspace (R 9, p 3, v 6, a 6, f 6): 60. Per coordinate:
     * the dissipation (3), the law (kp, kd, limit, acc) and the sinusoid's offset, w, phase: 10 */
    k->axis = PyMem_Calloc(60 * nb + 10 * n, sizeof(double));
    k->wrap = PyMem_Calloc(n, 1);
    if (!k->shape_n || !k->shape_2n || !k->parent || !k->axis || !k->wrap) {
        PyErr_NoMemory();
        goto fail;
    }
    k->prismatic = k->parent + nb;
    k->coord = k->prismatic + nb;
    double *b = k->axis;
    k->Rpl = b + 3 * nb; k->ppl = k->Rpl + 9 * nb; k->mass = k->ppl + 3 * nb;
    k->com = k->mass + nb; k->Ic = k->com + 3 * nb; k->scale = k->Ic + 9 * nb;
    k->shift = k->scale + nb; k->R = k->shift + nb; k->p = k->R + 9 * nb; k->v = k->p + 3 * nb;
    k->a = k->v + 6 * nb; k->f = k->a + 6 * nb;
    k->armature = k->f + 6 * nb; k->damping = k->armature + n; k->coulomb = k->damping + n;
    k->kp = k->coulomb + n; k->kd = k->kp + n; k->limit = k->kd + n; k->acc = k->limit + n;
    k->offset = k->acc + n; k->w = k->offset + n; k->phase = k->w + n;
    k->scaled = NULL;
    for (Py_ssize_t j = 0; j < nb; j++) {
        PyObject *pj = PySequence_GetItem(parent, j), *sj = PySequence_GetItem(prismatic, j),
                 *cj = PySequence_GetItem(coord, j);
        long pv = pj ? PyLong_AsLong(pj) : -2, cv = cj ? PyLong_AsLong(cj) : -1;
        int sv = sj ? PyObject_IsTrue(sj) : -1;
        Py_XDECREF(pj);
        Py_XDECREF(sj);
        Py_XDECREF(cj);
        if (PyErr_Occurred()) goto fail;
        if (pv < -1 || pv >= j) {
            PyErr_Format(PyExc_ValueError, "body %zd: parent %ld must come before it (or be -1)",
                         j, pv);
            goto fail;
        }
        if (cv < 0 || cv >= n) {
            PyErr_Format(PyExc_ValueError, "body %zd: coordinate %ld is not one of the %zd", j,
                         cv, n);
            goto fail;
        }
        k->parent[j] = (int)pv;
        k->prismatic[j] = sv;
        k->coord[j] = (int)cv;
    }
    if (copy_values(scale, k->scale, nb, "scaling") ||
        copy_values(shift, k->shift, nb, "offset") ||
        copy_values(axis, k->axis, 3 * nb, "axis") ||
        copy_values(rot, k->Rpl, 9 * nb, "rotation") ||
        copy_values(tr, k->ppl, 3 * nb, "translation") ||
        copy_values(mass, k->mass, nb, "mass") || copy_values(com, k->com, 3 * nb, "com") ||
        copy_values(inertia, k->Ic, 9 * nb, "inertia") ||
        copy_values(arm, k->armature, n, "armature") ||
        copy_values(damp, k->damping, n, "damping") ||
        copy_values(coul, k->coulomb, n, "coulomb") || copy_values(g, k->g, 3, "gravity"))
        goto fail;
    k->friction_width = width;
    for (Py_ssize_t i = 0; i < n; i++) {
        if (k->damping[i] != 0.0) k->dissipative = 1;
        if (k->coulomb[i] != 0.0) k->coulombic = 1;
    }
    return (PyObject *)k;
fail:
    Py_DECREF(k);
    return NULL;
}

static PyObject *Kernel_rnea(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "rnea(q, v, a)");
        return NULL;
    }
    Py_buffer b[3];
    PyObject *h[3] = {NULL, NULL, NULL};
    int got = 0;
    const char *what[3] = {"q", "v", "a"};
    for (; got < 3; got++)
        if (view_of(args[got], &b[got], &h[got], k->n, 0, what[got]) != 0) break;
    PyObject *out = NULL;
    double *tau;
    if (got == 3 && (out = new_array(k->shape_n, &tau)))
        rnea(k, b[0].buf, b[1].buf, b[2].buf, tau);
    for (int i = 0; i < got; i++) release(&b[i], h[i]);
    return out;
}

/* law(x, ref) -> (u, z, clipped): (10), (7) and the saturation at the state x */
static PyObject *Kernel_law(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "law(x, ref)");
        return NULL;
    }
    const int n = k->n;
    Py_buffer bx, br;
    PyObject *hx, *hr;
    if (view_of(args[0], &bx, &hx, 2 * n, 0, "x") != 0) return NULL;
    if (view_of(args[1], &br, &hr, 3 * n, n, "ref") != 0) {
        release(&bx, hx);
        return NULL;
    }
    double *u, *z;
    PyObject *U = new_array(k->shape_n, &u), *Z = U ? new_array(k->shape_2n, &z) : NULL;
    PyObject *out = NULL;
    if (Z) {
        const double *x = bx.buf, *ref = br.buf;
        error_of(k, x, ref, z);
        law_on_error(k, x, z, ref + 2 * n, u);
        PyObject *sat = saturate(k, u);
        out = sat ? PyTuple_Pack(3, U, Z, sat) : NULL;
        Py_XDECREF(sat);
    }
    Py_XDECREF(U);
    Py_XDECREF(Z);
    release(&bx, hx);
    release(&br, hr);
    return out;
}

static PyObject *no_reference(void) {
    PyErr_SetString(PyExc_RuntimeError, "no sinusoid reference set (set_sinusoid)");
    return NULL;
}

/* cycle(t, x) -> (u, z, ref, clipped): the reference at t and the law at x, one call */
static PyObject *Kernel_cycle(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "cycle(t, x)");
        return NULL;
    }
    if (!k->rows) return no_reference();
    const int n = k->n;
    double t = PyFloat_AsDouble(args[0]);
    if (t == -1.0 && PyErr_Occurred()) return NULL;
    Py_buffer bx;
    PyObject *hx;
    if (view_of(args[1], &bx, &hx, 2 * n, 0, "x") != 0) return NULL;
    double *u, *z, *ref;
    PyObject *U = new_array(k->shape_n, &u), *Z = U ? new_array(k->shape_2n, &z) : NULL;
    PyObject *F = Z ? new_array(k->shape_ref, &ref) : NULL, *out = NULL;
    if (F) {
        cycle_into(k, t, bx.buf, ref, z, u);
        PyObject *sat = saturate(k, u);
        out = sat ? PyTuple_Pack(4, U, Z, F, sat) : NULL;
        Py_XDECREF(sat);
    }
    Py_XDECREF(U);
    Py_XDECREF(Z);
    Py_XDECREF(F);
    release(&bx, hx);
    return out;
}

static PyObject *Kernel_set_gains(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    k->version++; /* an armed lane is for the kernel as it was */
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "set_gains(kp, kd)");
        return NULL;
    }
    if (copy_values(args[0], k->kp, k->n, "kp") || copy_values(args[1], k->kd, k->n, "kd"))
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *Kernel_set_limits(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    k->version++; /* an armed lane is for the kernel as it was */
    if (nargs != 1) {
        PyErr_SetString(PyExc_TypeError, "set_limits(effort_limit)");
        return NULL;
    }
    if (copy_values(args[0], k->limit, k->n, "effort_limit")) return NULL;
    k->limited = 0;
    for (int i = 0; i < k->n; i++)
        if (isfinite(k->limit[i])) k->limited = 1;
    Py_RETURN_NONE;
}

static PyObject *Kernel_set_wrap(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    k->version++; /* an armed lane is for the kernel as it was */
    if (nargs != 1) {
        PyErr_SetString(PyExc_TypeError, "set_wrap(mask)");
        return NULL;
    }
    double *mask = PyMem_Calloc(k->n, sizeof(double));
    if (!mask) return PyErr_NoMemory();
    if (copy_values(args[0], mask, k->n, "wrap")) {
        PyMem_Free(mask);
        return NULL;
    }
    k->wrapping = 0;
    for (int i = 0; i < k->n; i++) {
        k->wrap[i] = mask[i] != 0.0;
        k->wrapping |= k->wrap[i];
    }
    PyMem_Free(mask);
    Py_RETURN_NONE;
}

/* set_sinusoid(offset, scaled, w, phase): scaled is (rows, n), amplitude w^k per row k;
 * set_sinusoid(None): no reference of its own (cycle and reference raise) */
static PyObject *Kernel_set_sinusoid(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    k->version++; /* an armed lane is for the kernel as it was */
    if (nargs == 1 && args[0] == Py_None) {
        k->rows = 0;
        Py_RETURN_NONE;
    }
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "set_sinusoid(offset, scaled, w, phase) or (None)");
        return NULL;
    }
    const int n = k->n;
    Py_buffer bs;
    PyObject *hs;
    if (view_of(args[1], &bs, &hs, n, n, "scaled") != 0) return NULL;
    Py_ssize_t rows = bs.shape[0];
    release(&bs, hs);
    if (rows < 3) {
        PyErr_SetString(PyExc_ValueError, "the sinusoid needs rows q_d, dq_d, ddq_d at least");
        return NULL;
    }
    double *scaled = PyMem_Calloc(rows * n, sizeof(double));
    PyObject *shape = Py_BuildValue("(nn)", rows, (Py_ssize_t)n);
    if (!scaled || !shape) {
        PyMem_Free(scaled);
        Py_XDECREF(shape);
        return PyErr_NoMemory();
    }
    if (copy_values(args[1], scaled, rows * n, "scaled") ||
        copy_values(args[0], k->offset, n, "offset") || copy_values(args[2], k->w, n, "w") ||
        copy_values(args[3], k->phase, n, "phase")) {
        PyMem_Free(scaled);
        Py_DECREF(shape);
        k->rows = 0;
        return NULL;
    }
    PyMem_Free(k->scaled);
    k->scaled = scaled;
    Py_XSETREF(k->shape_ref, shape);
    k->rows = (int)rows;
    Py_RETURN_NONE;
}

/* set_flow(Phi, Gamma): e^{A h} and ∫₀ʰ e^{A s} ds of the designed A, for flow_held */
static PyObject *Kernel_set_flow(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    k->version++; /* an armed lane is for the kernel as it was */
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "set_flow(Phi, Gamma)");
        return NULL;
    }
    const Py_ssize_t m = 2 * k->n;
    double *flow = PyMem_Calloc(2 * m * m, sizeof(double));
    if (!flow) return PyErr_NoMemory();
    if (copy_values(args[0], flow, m * m, "Phi") ||
        copy_values(args[1], flow + m * m, m * m, "Gamma")) {
        PyMem_Free(flow);
        return NULL;
    }
    PyMem_Free(k->flow);
    k->flow = flow;
    Py_RETURN_NONE;
}

/* flow_held(t_h, z, d, ref_h) -> (x_h, z_h, ref_h, u_h, clipped): the closed loop on its own
 * model over the hold's horizon, z_h = Phi z + Gamma d (d None: no correction), the reference
 * at t_h (ref_h None: the kernel's sinusoid), x_h = z_h + (q_d, q̇_d), and the law there —
 * ComputedTorqueController.closed_loop_held in one call */
static PyObject *Kernel_flow_held(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "flow_held(t_h, z, d, ref_h)");
        return NULL;
    }
    if (!k->flow) {
        PyErr_SetString(PyExc_RuntimeError, "no flow set (set_flow)");
        return NULL;
    }
    if (args[3] == Py_None && !k->rows) return no_reference();
    const int n = k->n, m = 2 * n;
    double t = PyFloat_AsDouble(args[0]);
    if (t == -1.0 && PyErr_Occurred()) return NULL;
    Py_buffer bz, bd, br;
    PyObject *hz, *hd = NULL, *hr = NULL, *out = NULL;
    PyObject *X = NULL, *Z = NULL, *F = NULL, *U = NULL;
    int got_d = 0, got_r = 0;
    if (view_of(args[1], &bz, &hz, m, 0, "z") != 0) return NULL;
    if (args[2] != Py_None) {
        if (view_of(args[2], &bd, &hd, m, 0, "d") != 0) goto done;
        got_d = 1;
    }
    if (args[3] != Py_None) {
        if (view_of(args[3], &br, &hr, 3 * n, n, "ref_h") != 0) goto done;
        got_r = 1;
        F = args[3];
        Py_INCREF(F);
    }
    double *x, *zh, *ref, *u;
    if (!(X = new_array(k->shape_2n, &x)) || !(Z = new_array(k->shape_2n, &zh)) ||
        !(U = new_array(k->shape_n, &u)))
        goto done;
    if (got_r) {
        ref = (double *)br.buf;
    } else {
        if (!(F = new_array(k->shape_ref, &ref))) goto done;
        sinusoid(k, t, ref);
    }
    flow_into(k, bz.buf, got_d ? (const double *)bd.buf : NULL, ref, zh, x, u);
    PyObject *sat = saturate(k, u);
    out = sat ? PyTuple_Pack(5, X, Z, F, U, sat) : NULL;
    Py_XDECREF(sat);
done:
    Py_XDECREF(X);
    Py_XDECREF(Z);
    Py_XDECREF(F);
    Py_XDECREF(U);
    if (got_r) release(&br, hr);
    if (got_d) release(&bd, hd);
    release(&bz, hz);
    return out;
}

/* ---- the command lane: the computed-torque node's steady state in one call ------------------
 * fblin_ros.ros.command_lane arms it after each state (the node's and the hold's state for the
 * next one) and calls lane_step with the next state's CDR bytes: the JointState read in its
 * cached layout, the checks, the stamp's order, the law, the predictive hold (the period
 * estimate, the model correction, the closed-form flow, the law there and the blend) and the
 * command's CDR bytes — what ComputedTorqueNode._on_state does before its publish, the same
 * operations in the same order (bit for bit, tested), with the results in lane_out for the
 * node's bookkeeping after the publish. Anything else — a new layout, a stamp not newer, a gap,
 * a NaN, a saturated command, a period whose flow or hold instant is not cached, a setter
 * called since the arming — returns a reason code and changes nothing: the node's Python path
 * takes the state. A step disarms the lane. */
#define L_T0 0
#define L_NEWEST 1
#define L_TLAST 2
#define L_T 3        /* the period estimate before this state */
#define L_C 4        /* the model correction's gain c */
#define L_MAXGAP 5
#define L_H 6        /* the horizon the kernel's flow is for */
#define L_THETA_T 7  /* the period the hold instant is for */
#define L_B 8        /* 2 theta */
#define L_HAS_D 9
#define L_HAS_RATE 10
#define L_MODE 11    /* 0: zoh, 1: predictive */
#define L_REFINE 12
#define L_NWIN 13
#define L_WINMAX 14
#define L_WIN 15     /* the period estimator's intervals, oldest first */
#define L_WIN_CAP 32
#define L_SIZE (L_WIN + L_WIN_CAP) /* then d, x_prev, rate: 2n each */
#define LANE_REGULAR 0.25 /* fblin_ros.laws.hold.REGULAR_INTERVAL */

enum { LANE_DONE = 0, LANE_UNARMED, LANE_LAYOUT, LANE_NOT_FINITE, LANE_NOT_NEWER, LANE_GAP,
       LANE_NO_REFERENCE, LANE_SATURATED, LANE_PERIOD_MOVED, LANE_COMMAND_NOT_FINITE };

typedef struct Lane {
    /* the JointState layout: bytes 12..12+key_len (frame, names), the sequences' counts */
    unsigned char *key;
    Py_ssize_t key_len, len, count_at[3], pos_at, vel_at;
    uint32_t count[3];
    int *idx; /* n: the message's index of each joint */
    int have_layout;
    /* the command: Float64MultiArray CDR, its values at prefix_len */
    char *prefix;
    Py_ssize_t prefix_len;
    int *order; /* n: the joint of each command slot */
    int *angles, n_angles; /* the hold's angle states (the residual wraps them) */
    /* armed: the node's and the hold's state for the next state */
    int armed, pending_rate;
    unsigned long version;
    double *s;
    int rows; /* the reference rows lane_out is laid out for */
    PyObject *out;
    double *o;
} Lane;

static void lane_free(Lane *lane) {
    if (!lane) return;
    PyMem_Free(lane->key);
    PyMem_Free(lane->prefix);
    PyMem_Free(lane->idx); /* and order and angles, in the same block */
    PyMem_Free(lane->s);
    Py_XDECREF(lane->out);
    PyMem_Free(lane);
}

static int int_values(PyObject *seq, int *dst, Py_ssize_t count, int bound, const char *what) {
    PyObject *fast = PySequence_Fast(seq, what);
    if (!fast) return -1;
    int ok = PySequence_Fast_GET_SIZE(fast) == count;
    for (Py_ssize_t i = 0; ok && i < count; i++) {
        long v = PyLong_AsLong(PySequence_Fast_GET_ITEM(fast, i));
        ok = !PyErr_Occurred() && v >= 0 && v < bound;
        if (ok) dst[i] = (int)v;
    }
    Py_DECREF(fast);
    if (!ok && !PyErr_Occurred())
        PyErr_Format(PyExc_ValueError, "%s: %zd indices in [0, %d) expected", what, count, bound);
    return ok ? 0 : -1;
}

/* lane_setup(prefix, order, angles): the command's CDR bytes before its n values (a
 * Float64MultiArray without layout: nothing after them), the joint of each command slot, and the
 * states the hold's residual wraps. Disarms. */
static PyObject *Kernel_lane_setup(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3 || !PyBytes_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "lane_setup(prefix: bytes, order, angles)");
        return NULL;
    }
#if !defined(__BYTE_ORDER__) || __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
    PyErr_SetString(PyExc_RuntimeError, "the command lane reads little-endian CDR natively");
    return NULL;
#endif
    const int n = k->n;
    Py_ssize_t n_angles = PySequence_Size(args[2]);
    if (n_angles < 0) return NULL;
    Lane *lane = k->lane;
    if (!lane) {
        lane = k->lane = PyMem_Calloc(1, sizeof(Lane));
        if (lane) {
            lane->s = PyMem_Calloc(L_SIZE + 6 * n, sizeof(double));
            lane->idx = PyMem_Calloc(4 * n, sizeof(int));
        }
        if (!lane || !lane->s || !lane->idx) {
            lane_free(lane);
            k->lane = NULL;
            return PyErr_NoMemory();
        }
        lane->order = lane->idx + n;
        lane->angles = lane->order + n;
    }
    lane->armed = lane->pending_rate = 0;
    if (n_angles > 2 * n) {
        PyErr_SetString(PyExc_ValueError, "more angle states than states");
        return NULL;
    }
    if (int_values(args[1], lane->order, n, n, "order") ||
        int_values(args[2], lane->angles, n_angles, 2 * n, "angles"))
        return NULL;
    lane->n_angles = (int)n_angles;
    Py_ssize_t len = PyBytes_GET_SIZE(args[0]);
    char *prefix = PyMem_Malloc(len ? len : 1);
    if (!prefix) return PyErr_NoMemory();
    memcpy(prefix, PyBytes_AS_STRING(args[0]), len);
    PyMem_Free(lane->prefix);
    lane->prefix = prefix;
    lane->prefix_len = len;
    Py_RETURN_NONE;
}

static Lane *lane_of(Kernel *k) {
    if (!k->lane) PyErr_SetString(PyExc_RuntimeError, "no command lane (lane_setup)");
    return k->lane;
}

/* lane_layout(key, length, count_at, counts, pos_at, vel_at, idx): the JointState layout the
 * node's reader cached — bytes 12.. of the frame and names, the message's length, where the
 * position, velocity and effort counts are and what they are, where the positions and velocities
 * start, and the message's index of each joint. Disarms. */
static PyObject *Kernel_lane_layout(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    Lane *lane = lane_of(k);
    if (!lane) return NULL;
    if (nargs != 7 || !PyBytes_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError,
                        "lane_layout(key: bytes, length, count_at, counts, pos_at, vel_at, idx)");
        return NULL;
    }
    lane->armed = lane->pending_rate = 0;
    lane->have_layout = 0;
    Py_ssize_t key_len = PyBytes_GET_SIZE(args[0]);
    Py_ssize_t len = PyLong_AsSsize_t(args[1]), pos_at = PyLong_AsSsize_t(args[4]),
               vel_at = PyLong_AsSsize_t(args[5]);
    if (PyErr_Occurred()) return NULL;
    int at[3], counts[3];
    if (int_values(args[2], at, 3, (int)len, "count_at") ||
        int_values(args[3], counts, 3, 1 << 30, "counts"))
        return NULL;
    const int n = k->n, m = counts[0];
    int inside = 12 + key_len <= len && pos_at >= 0 && vel_at >= 0 && pos_at + 8 * m <= len &&
                 vel_at + 8 * m <= len;
    for (int i = 0; i < 3; i++) inside &= at[i] + 4 <= len;
    if (m != counts[1] || m < n || !inside) {
        PyErr_SetString(PyExc_ValueError, "lane_layout: a layout of as many positions as "
                        "velocities, for every joint, inside the message");
        return NULL;
    }
    if (int_values(args[6], lane->idx, n, m, "idx")) return NULL;
    unsigned char *key = PyMem_Malloc(key_len ? key_len : 1);
    if (!key) return PyErr_NoMemory();
    memcpy(key, PyBytes_AS_STRING(args[0]), key_len);
    PyMem_Free(lane->key);
    lane->key = key;
    lane->key_len = key_len;
    lane->len = len;
    for (int i = 0; i < 3; i++) {
        lane->count_at[i] = at[i];
        lane->count[i] = (uint32_t)counts[i];
    }
    lane->pos_at = pos_at;
    lane->vel_at = vel_at;
    lane->have_layout = 1;
    Py_RETURN_NONE;
}

/* lane_arm(state): the block of L_SIZE + 6n values (fblin_ros.ros.command_lane); the lane runs
 * one step with it unless a setter is called first */
static PyObject *Kernel_lane_arm(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    Lane *lane = lane_of(k);
    if (!lane) return NULL;
    if (nargs != 1) {
        PyErr_SetString(PyExc_TypeError, "lane_arm(state)");
        return NULL;
    }
    lane->armed = lane->pending_rate = 0;
    if (!lane->have_layout) {
        PyErr_SetString(PyExc_RuntimeError, "no JointState layout (lane_layout)");
        return NULL;
    }
    if (copy_values(args[0], lane->s, L_SIZE + 6 * k->n, "state")) return NULL;
    const double *s = lane->s;
    if (!(s[L_WINMAX] >= 1.0 && s[L_WINMAX] <= L_WIN_CAP && s[L_NWIN] >= 0.0 &&
          s[L_NWIN] <= s[L_WINMAX] && (s[L_MODE] == 0.0 || k->flow))) {
        PyErr_SetString(PyExc_ValueError, "lane_arm: a period window of 1..32 intervals (and a "
                        "flow for the predictive hold)");
        return NULL;
    }
    if (!lane->out || lane->rows != k->rows) { /* lane_out: see Kernel_lane_step */
        PyObject *shape = PyLong_FromLong(13 * k->n + 2 * k->rows * k->n + 7);
        PyObject *out = shape ? new_array(shape, &lane->o) : NULL;
        Py_XDECREF(shape);
        if (!out) return NULL;
        Py_XSETREF(lane->out, out);
        lane->rows = k->rows;
    }
    lane->version = k->version;
    lane->armed = 1;
    Py_RETURN_NONE;
}

static PyObject *Kernel_lane_disarm(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    (void)args;
    (void)nargs;
    if (k->lane) k->lane->armed = k->lane->pending_rate = 0;
    Py_RETURN_NONE;
}

static inline double le_f64(const unsigned char *p) {
    double v;
    memcpy(&v, p, 8);
    return v;
}

static inline uint32_t le_u32(const unsigned char *p) {
    uint32_t v;
    memcpy(&v, p, 4);
    return v;
}

static int lane_finite_sum(const double *v, int count) { /* math.isfinite(sum(v.tolist())) */
    double s = 0.0;
    for (int i = 0; i < count; i++) s += v[i];
    return isfinite(s);
}

static int lane_clips(Kernel *k, const double *u) { /* saturate() would clip */
    if (k->limited)
        for (int i = 0; i < k->n; i++)
            if (u[i] > k->limit[i] || u[i] < -k->limit[i]) return 1;
    return 0;
}

/* the median of v[0..count) (sorted in place): PeriodEstimator.add's */
static double lane_median(double *v, int count) {
    for (int i = 1; i < count; i++) { /* insertion sort: at most L_WIN_CAP values */
        double key = v[i];
        int j = i - 1;
        while (j >= 0 && v[j] > key) {
            v[j + 1] = v[j];
            j--;
        }
        v[j + 1] = key;
    }
    return count % 2 ? v[count / 2] : 0.5 * (v[count / 2 - 1] + v[count / 2]);
}

/* After a step, the armed state is the next state's as the node's bookkeeping leaves it: the
 * newest stamp, the controller's time, the period's intervals and estimate, the correction and
 * the last state. The predictive hold with a correction still needs the model's rate at the
 * held state (the node's deferred Hold.finish): lane_rate arms it then; the others are armed. */
static void lane_advance(Lane *lane, int n, double t_abs, double t, double dt, double T,
                         double corrected) {
    double *s = lane->s, *o = lane->o;
    const int R = lane->rows * n;
    s[L_NEWEST] = t_abs;
    s[L_TLAST] = t;
    if (s[L_MODE] == 0.0) return; /* zoh: armed */
    int nwin = (int)s[L_NWIN];
    if (nwin == (int)s[L_WINMAX]) {
        memmove(s + L_WIN, s + L_WIN + 1, (nwin - 1) * sizeof(double));
        nwin--;
    }
    s[L_WIN + nwin] = dt;
    s[L_NWIN] = nwin + 1;
    s[L_T] = T;
    if (corrected != 0.0) {
        memcpy(s + L_SIZE, o + 11 * n + 2 * R, 2 * n * sizeof(double));
        s[L_HAS_D] = 1.0;
    }
    memcpy(s + L_SIZE + 2 * n, o, 2 * n * sizeof(double)); /* x_prev */
    if (s[L_C] > 0.0) { /* the rate at the held state: lane_rate */
        s[L_HAS_RATE] = 0.0;
        lane->armed = 0;
        lane->pending_rate = 1;
    }
}

/* lane_rate(rate): the model's rate at the last step's held state, f(x_h, u_h) (the node's
 * Hold.finish): the lane is armed for the next state, unless a setter was called since the step
 * (then False) */
static PyObject *Kernel_lane_rate(Kernel *k, PyObject *arg) {
    Lane *lane = lane_of(k);
    if (!lane) return NULL;
    if (!lane->pending_rate || lane->version != k->version) {
        lane->pending_rate = 0;
        Py_RETURN_FALSE;
    }
    if (copy_values(arg, lane->s + L_SIZE + 4 * k->n, 2 * k->n, "rate")) return NULL;
    lane->s[L_HAS_RATE] = 1.0;
    lane->pending_rate = 0;
    lane->armed = 1;
    Py_RETURN_TRUE;
}

/* lane_step(buf) -> the command's CDR bytes, or a reason code (int) the node's Python path takes
 * the state for (nothing changed). Results in lane_out, R = rows * n: x [0, 2n), z [2n, 4n),
 * ref [4n, 4n+R), x_h, z_h (2n each), ref_h (R), u_law, u_h, u (n each), d (2n), then t_abs,
 * t, dt, T, sec, nanosec and whether the model correction was updated. */
static PyObject *Kernel_lane_step(Kernel *k, PyObject *buf) {
    Lane *lane = k->lane;
    if (!lane || !lane->armed || lane->version != k->version || lane->rows != k->rows)
        return PyLong_FromLong(LANE_UNARMED);
    if (!PyBytes_Check(buf)) return PyLong_FromLong(LANE_LAYOUT);
    const unsigned char *b = (const unsigned char *)PyBytes_AS_STRING(buf);
    const Py_ssize_t len = PyBytes_GET_SIZE(buf);
    if (len != lane->len || b[0] != 0 || b[1] != 1 ||
        memcmp(b + 12, lane->key, lane->key_len) != 0)
        return PyLong_FromLong(LANE_LAYOUT);
    for (int i = 0; i < 3; i++)
        if (le_u32(b + lane->count_at[i]) != lane->count[i]) return PyLong_FromLong(LANE_LAYOUT);
    int32_t sec;
    memcpy(&sec, b + 4, 4);
    const uint32_t nsec = le_u32(b + 8);
    if (nsec >= 1000000000u) return PyLong_FromLong(LANE_LAYOUT); /* Python normalizes it */
    const int n = k->n, R = k->rows * n;
    const double *s = lane->s, *d_prev = s + L_SIZE, *x_prev = d_prev + 2 * n,
                 *rate = x_prev + 2 * n;
    double *o = lane->o, *x = o, *z = o + 2 * n, *ref = o + 4 * n, *xh = ref + R,
           *zh = xh + 2 * n, *refh = zh + 2 * n, *u0 = refh + R, *uh = u0 + n, *u = uh + n,
           *d = u + n, *sc = d + 2 * n;
    for (int i = 0; i < n; i++) {
        x[i] = le_f64(b + lane->pos_at + 8 * lane->idx[i]);
        x[n + i] = le_f64(b + lane->vel_at + 8 * lane->idx[i]);
    }
    const double t_abs = (double)sec + (double)nsec * 1e-9;
    if (!lane_finite_sum(x, 2 * n)) return PyLong_FromLong(LANE_NOT_FINITE);
    if (!(t_abs > s[L_NEWEST])) return PyLong_FromLong(LANE_NOT_NEWER);
    const double t = t_abs - s[L_T0], dt = t - s[L_TLAST];
    if (!(dt > 0.0) || dt > s[L_MAXGAP]) return PyLong_FromLong(LANE_GAP);
    if (!k->rows) return PyLong_FromLong(LANE_NO_REFERENCE);
    cycle_into(k, t, x, ref, z, u0);
    if (lane_clips(k, u0)) return PyLong_FromLong(LANE_SATURATED);
    double T = 0.0, corrected = 0.0;
    if (s[L_MODE] == 0.0) {
        memcpy(u, u0, n * sizeof(double));
    } else { /* Hold._observe, then Hold.command */
        const double T_before = s[L_T], c = s[L_C];
        const double *dd = s[L_HAS_D] != 0.0 ? d_prev : NULL;
        if (c > 0.0 && s[L_HAS_RATE] != 0.0 && fabs(dt - T_before) <= LANE_REGULAR * T_before) {
            residual_into(2 * n, x, x_prev, rate, dt, c, dd, lane->angles, lane->n_angles, d);
            dd = d;
            corrected = 1.0;
        } else if (dd) {
            memcpy(d, dd, 2 * n * sizeof(double));
            dd = d;
        }
        double win[L_WIN_CAP + 1];
        int nwin = (int)s[L_NWIN];
        const int first = nwin == (int)s[L_WINMAX];
        memcpy(win, s + L_WIN + first, (nwin - first) * sizeof(double));
        nwin -= first;
        win[nwin++] = dt;
        T = lane_median(win, nwin);
        const double h = 0.5 * T;
        if (!(fabs(s[L_H] - h) <= 1e-9 * h) ||
            (s[L_REFINE] != 0.0 && fabs(s[L_THETA_T] - T) > 1e-6 * T))
            return PyLong_FromLong(LANE_PERIOD_MOVED);
        sinusoid(k, t + h, refh);
        flow_into(k, z, dd, refh, zh, xh, uh);
        if (lane_clips(k, uh)) return PyLong_FromLong(LANE_SATURATED);
        const double bl = s[L_B];
        if (s[L_REFINE] != 0.0)
            blend_into(n, u0, uh, bl, u);
        else
            memcpy(u, uh, n * sizeof(double));
    }
    if (!lane_finite_sum(u, n)) return PyLong_FromLong(LANE_COMMAND_NOT_FINITE);
    sc[0] = t_abs;
    sc[1] = t;
    sc[2] = dt;
    sc[3] = T;
    sc[4] = (double)sec;
    sc[5] = (double)nsec;
    sc[6] = corrected;
    PyObject *cmd = PyBytes_FromStringAndSize(NULL, lane->prefix_len + 8 * (Py_ssize_t)n);
    if (!cmd) return NULL;
    char *w = PyBytes_AS_STRING(cmd);
    memcpy(w, lane->prefix, lane->prefix_len);
    for (int i = 0; i < n; i++) memcpy(w + lane->prefix_len + 8 * i, u + lane->order[i], 8);
    lane_advance(lane, n, t_abs, t, dt, T, corrected);
    return cmd;
}

static PyObject *Kernel_get_lane_out(Kernel *k, void *closure) {
    (void)closure;
    if (!k->lane || !k->lane->out) Py_RETURN_NONE;
    Py_INCREF(k->lane->out);
    return k->lane->out;
}

static PyObject *Kernel_get_n(Kernel *k, void *closure) {
    (void)closure;
    return PyLong_FromLong(k->n);
}

static PyMethodDef Kernel_methods[] = {
    {"rnea", (PyCFunction)(void (*)(void))Kernel_rnea, METH_FASTCALL,
     "rnea(q, v, a) -> M(q) a + C(q, v) v + N(q) (no dissipation), pinocchio's rnea"},
    {"law", (PyCFunction)(void (*)(void))Kernel_law, METH_FASTCALL,
     "law(x, ref) -> (u, z, clipped): computed_torque_x clipped into the effort limits, and the "
     "clipped joints (None: none)"},
    {"cycle", (PyCFunction)(void (*)(void))Kernel_cycle, METH_FASTCALL,
     "cycle(t, x) -> (u, z, ref, clipped): reference(t), then law(x, ref)"},
    {"set_flow", (PyCFunction)(void (*)(void))Kernel_set_flow, METH_FASTCALL,
     "set_flow(Phi, Gamma): the closed loop's flow over the hold's horizon"},
    {"flow_held", (PyCFunction)(void (*)(void))Kernel_flow_held, METH_FASTCALL,
     "flow_held(t_h, z, d, ref_h) -> (x_h, z_h, ref_h, u_h, clipped): z_h = Phi z + Gamma d, "
     "the law at x_h = z_h + ref_h[:2] (ref_h None: the sinusoid at t_h)"},
    {"set_gains", (PyCFunction)(void (*)(void))Kernel_set_gains, METH_FASTCALL,
     "set_gains(kp, kd)"},
    {"set_limits", (PyCFunction)(void (*)(void))Kernel_set_limits, METH_FASTCALL,
     "set_limits(effort_limit): inf for none"},
    {"set_wrap", (PyCFunction)(void (*)(void))Kernel_set_wrap, METH_FASTCALL,
     "set_wrap(mask): per joint, wrap the position error to (-pi, pi]"},
    {"set_sinusoid", (PyCFunction)(void (*)(void))Kernel_set_sinusoid, METH_FASTCALL,
     "set_sinusoid(offset, scaled, w, phase) or set_sinusoid(None)"},
    {"lane_setup", (PyCFunction)(void (*)(void))Kernel_lane_setup, METH_FASTCALL,
     "lane_setup(prefix, order, angles): the command lane's command bytes and the hold's angles"},
    {"lane_layout", (PyCFunction)(void (*)(void))Kernel_lane_layout, METH_FASTCALL,
     "lane_layout(key, length, count_at, counts, pos_at, vel_at, idx): the JointState layout"},
    {"lane_arm", (PyCFunction)(void (*)(void))Kernel_lane_arm, METH_FASTCALL,
     "lane_arm(state): the node's and the hold's state for the next step"},
    {"lane_rate", (PyCFunction)Kernel_lane_rate, METH_O,
     "lane_rate(rate): the model's rate at the last step's held state; armed again (True)"},
    {"lane_disarm", (PyCFunction)(void (*)(void))Kernel_lane_disarm, METH_FASTCALL,
     "lane_disarm(): the next step returns a reason code"},
    {"lane_step", (PyCFunction)Kernel_lane_step, METH_O,
     "lane_step(buf) -> command CDR bytes, or the int reason the Python path takes the state"},
    {NULL, NULL, 0, NULL}};

static PyGetSetDef Kernel_getset[] = {{"n", (getter)Kernel_get_n, NULL, "joints", NULL},
                                      {"lane_out", (getter)Kernel_get_lane_out, NULL,
                                       "the last lane_step's results (None before lane_arm)",
                                       NULL},
                                      {NULL, NULL, NULL, NULL, NULL}};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "fblin_ros.laws._kernels.ComputedTorqueKernel",
    .tp_doc = "The computed-torque cycle of one URDF chain (fblin_ros.laws.compiled)",
    .tp_basicsize = sizeof(Kernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = Kernel_new,
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_methods = Kernel_methods,
    .tp_getset = Kernel_getset,
};

/* ---- rk_floats (fblin_ros.laws.hold), the mobile kernels' prediction ---------------------- */
#define RK_MAX 8 /* the most states or compensator values a kernel predicts */

/* (ẋ, ξ̇) of a closed loop at (t, x, ξ), with the model correction d (NULL: none) */
typedef void (*rk_stage)(const void *kernel, double t, const double *x, const double *xi,
                         const double *d, double *dx, double *m);

/* one step of `stages` (1, 2, 4) Runge-Kutta stages over h from the first stage's rates
 * (k1, m1): rk_floats' operations in its order, so its bits */
static void rk_step(const void *kernel, rk_stage stage, int nx, int nxi, double t,
                    const double *x, const double *xi, double h, int stages, const double *d,
                    const double *k1, const double *m1, double *xh, double *xih) {
    double k2[RK_MAX], k3[RK_MAX], k4[RK_MAX], m2[RK_MAX], m3[RK_MAX], m4[RK_MAX];
    double xs[RK_MAX], xis[RK_MAX];
    if (stages == 1) {
        for (int i = 0; i < nx; i++) xh[i] = x[i] + h * k1[i];
        for (int i = 0; i < nxi; i++) xih[i] = xi[i] + h * m1[i];
        return;
    }
    const double h2 = 0.5 * h;
    for (int i = 0; i < nx; i++) xs[i] = x[i] + h2 * k1[i];
    for (int i = 0; i < nxi; i++) xis[i] = xi[i] + h2 * m1[i];
    stage(kernel, t + h2, xs, xis, d, k2, m2);
    if (stages == 2) {
        for (int i = 0; i < nx; i++) xh[i] = x[i] + h * k2[i];
        for (int i = 0; i < nxi; i++) xih[i] = xi[i] + h * m2[i];
        return;
    }
    for (int i = 0; i < nx; i++) xs[i] = x[i] + h2 * k2[i];
    for (int i = 0; i < nxi; i++) xis[i] = xi[i] + h2 * m2[i];
    stage(kernel, t + h2, xs, xis, d, k3, m3);
    for (int i = 0; i < nx; i++) xs[i] = x[i] + h * k3[i];
    for (int i = 0; i < nxi; i++) xis[i] = xi[i] + h * m3[i];
    stage(kernel, t + h, xs, xis, d, k4, m4);
    const double s = h / 6.0;
    for (int i = 0; i < nx; i++) xh[i] = x[i] + s * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    for (int i = 0; i < nxi; i++) xih[i] = xi[i] + s * (m1[i] + 2.0 * (m2[i] + m3[i]) + m4[i]);
}

/* the "stages must be 1, 2 or 4" check of a held() call: the count, or -1 with an error */
static long rk_stages(PyObject *arg) {
    const long stages = PyLong_AsLong(arg);
    if (stages == -1 && PyErr_Occurred()) return -1;
    if (stages != 1 && stages != 2 && stages != 4) {
        PyErr_Format(PyExc_ValueError, "stages must be 1, 2 or 4, got %ld", stages);
        return -1;
    }
    return stages;
}

/* (x_h, *law): a held() call's result, the predicted state before the law there; steals both
 * references (either NULL: NULL, the other released) */
static PyObject *held_result(PyObject *x_h, PyObject *law) {
    PyObject *out = x_h && law ? PyTuple_New(1 + PyTuple_GET_SIZE(law)) : NULL;
    if (out) {
        PyTuple_SET_ITEM(out, 0, x_h);
        x_h = NULL;
        for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(law); i++) {
            PyObject *item = PyTuple_GET_ITEM(law, i);
            Py_INCREF(item);
            PyTuple_SET_ITEM(out, i + 1, item);
        }
    }
    Py_XDECREF(x_h);
    Py_XDECREF(law);
    return out;
}

/* ---- the unicycle's dynamic feedback linearization (fblin_ros.laws.unicycle) ---------------- */
/* UnicycleKernel: the twin, the same operations in the same order (so the same bits), of
 * UnicycleController._law — (45)-(47) with rules 2-4 on floats — with its planar reference
 * (Circle, FigureEight, StraightLine: their `flat`), and of closed_loop_held: the closed loop
 * h ahead by rk_floats' Runge-Kutta stages through the law and the kinematics (42) plus the
 * model correction d, then the law there. The Python code stays the readable version and the
 * fallback (another reference, a prediction model with drive limits). */
enum { REF_NONE = 0, REF_CIRCLE = 1, REF_FIGURE_EIGHT = 2, REF_LINE = 3 };
enum { XI_AT_BOUND = 1, SPEED_LIMITED = 2, SATURATED = 4, REFERENCE_STOPPED = 8, STANDSTILL = 16 };

typedef struct {
    PyObject_HEAD
    double k[8];      /* UnicycleGains.flat */
    double kd_bar;
    double sigma, xi_lo, xi_hi, w_max, r2;
    int ref_kind;
    double ref[6];    /* the reference's figures, by kind (unicycle_reference_flat) */
    double origin;    /* reference time = t - origin (0 for absolute time) */
    PyObject *shape_2, *shape_1, *shape_4, *shape_ref, *shape_3;
} UnicycleKernel;

typedef struct {
    double u1, u2, xi_dot, e[4], r[6];
    int flags;
} UnicycleLaw;

/* the reference's flat(t): (y1d, y2d, ẏ1d, ẏ2d, ÿ1d, ÿ2d), as fblin_ros.references.planar */
static void unicycle_reference_flat(const UnicycleKernel *k, double t, double *out) {
    const double *p = k->ref;
    if (k->ref_kind == REF_CIRCLE) { /* center x, y, radius, omega, phase */
        const double th = p[3] * t + p[4];
        const double c = cos(th), s = sin(th), r = p[2], w = p[3];
        const double rw = r * w, rww = rw * w;
        out[0] = p[0] + r * c; out[1] = p[1] + r * s;
        out[2] = -rw * s; out[3] = rw * c;
        out[4] = -rww * c; out[5] = -rww * s;
    } else if (k->ref_kind == REF_FIGURE_EIGHT) { /* center x, y, a, b, omega, phase */
        const double th = p[4] * t + p[5];
        const double s1 = sin(th), c1 = cos(th);
        const double s2 = 2.0 * s1 * c1, c2 = c1 * c1 - s1 * s1;
        const double w = p[4], a = p[2], hb = 0.5 * p[3];
        out[0] = p[0] + a * s1; out[1] = p[1] + hb * s2;
        out[2] = a * w * c1; out[3] = 2.0 * hb * w * c2;
        out[4] = -a * w * w * s1; out[5] = -4.0 * hb * w * w * s2;
    } else { /* REF_LINE: start x, y, velocity x, y */
        out[0] = p[0] + p[2] * t; out[1] = p[1] + p[3] * t;
        out[2] = p[2]; out[3] = p[3];
        out[4] = 0.0; out[5] = 0.0;
    }
}

/* UnicycleController._law(t, x1, x2, x3, xi) */
static void unicycle_law(const UnicycleKernel *k, double t, double x1, double x2, double x3,
                         double xi, UnicycleLaw *o) {
    double *r = o->r;
    const double *g = k->k;
    unicycle_reference_flat(k, t - k->origin, r);
    const double sig = k->sigma, sxi = sig * xi;
    const int at_low = sxi <= k->xi_lo, at_high = sxi >= k->xi_hi;
    const double xi_eff = sig * (at_low ? k->xi_lo : at_high ? k->xi_hi : sxi);
    /* _dfl: (47), (46), (45) */
    const double c = cos(x3), s = sin(x3);
    const double e1 = x1 - r[0], e2 = x2 - r[1];
    double ed1 = xi_eff * c - r[2], ed2 = xi_eff * s - r[3];
    const double v1 = r[4] - g[0] * e1 - g[1] * e2 - g[4] * ed1 - g[5] * ed2;
    const double v2 = r[5] - g[2] * e1 - g[3] * e2 - g[6] * ed1 - g[7] * ed2;
    double u2 = (v2 * c - v1 * s) / xi_eff, xi_dot = v1 * c + v2 * s, u1;
    const int ref_stopped = r[2] * r[2] + r[3] * r[3] < k->xi_lo * k->xi_lo;
    const int standstill = ref_stopped && e1 * e1 + e2 * e2 < k->r2;
    int saturated = 0;
    if (standstill) {
        u1 = u2 = 0.0;
        xi_dot = -k->kd_bar * (xi_eff - sig * k->xi_lo);
        ed1 = -r[2];
        ed2 = -r[3];
    } else {
        u1 = xi_eff;
        if ((at_low && sig * xi_dot < 0.0) || (at_high && sig * xi_dot > 0.0)) xi_dot = 0.0;
        if (u2 > k->w_max) {
            u2 = k->w_max;
            saturated = 1;
        } else if (u2 < -k->w_max) {
            u2 = -k->w_max;
            saturated = 1;
        }
    }
    o->u1 = u1; o->u2 = u2; o->xi_dot = xi_dot;
    o->e[0] = e1; o->e[1] = e2; o->e[2] = ed1; o->e[3] = ed2;
    o->flags = (at_low && !standstill ? XI_AT_BOUND : 0) | (at_high ? SPEED_LIMITED : 0) |
               (saturated ? SATURATED : 0) | (ref_stopped ? REFERENCE_STOPPED : 0) |
               (standstill ? STANDSTILL : 0);
}

/* (u, xi_dot, error, reference, flags) of a law as arrays (shapes (2,), (1,), (4,), (3, 2)) */
static PyObject *unicycle_outputs(const UnicycleKernel *k, const UnicycleLaw *o) {
    double *u, *xd, *e, *r;
    PyObject *au = new_array(k->shape_2, &u), *axd = au ? new_array(k->shape_1, &xd) : NULL;
    PyObject *ae = axd ? new_array(k->shape_4, &e) : NULL;
    PyObject *ar = ae ? new_array(k->shape_ref, &r) : NULL;
    if (!ar) {
        Py_XDECREF(au); Py_XDECREF(axd); Py_XDECREF(ae);
        return NULL;
    }
    u[0] = o->u1; u[1] = o->u2; xd[0] = o->xi_dot;
    memcpy(e, o->e, sizeof o->e);
    memcpy(r, o->r, sizeof o->r);
    return Py_BuildValue("(NNNNi)", au, axd, ae, ar, o->flags);
}

static int floats_of(PyObject *const *args, Py_ssize_t count, double *out) {
    for (Py_ssize_t i = 0; i < count; i++) {
        out[i] = PyFloat_AsDouble(args[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

/* UnicycleKernel(gains8, kd_bar, sigma, xi_min, max_speed, max_turn_rate, stop_radius2) */
static PyObject *UnicycleKernel_new(PyTypeObject *type, PyObject *args, PyObject *kwds) {
    PyObject *gains;
    double kd_bar, sigma, lo, hi, w_max, r2;
    static char *names[] = {"gains", "kd_bar", "sigma", "xi_min", "max_speed",
                            "max_turn_rate", "stop_radius2", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "Odddddd", names, &gains, &kd_bar, &sigma,
                                     &lo, &hi, &w_max, &r2))
        return NULL;
    UnicycleKernel *k = (UnicycleKernel *)type->tp_alloc(type, 0);
    if (!k) return NULL;
    if (copy_values(gains, k->k, 8, "gains (UnicycleGains.flat)") != 0) {
        Py_DECREF(k);
        return NULL;
    }
    k->kd_bar = kd_bar; k->sigma = sigma; k->xi_lo = lo; k->xi_hi = hi;
    k->w_max = w_max; k->r2 = r2;
    k->ref_kind = REF_NONE;
    k->shape_2 = PyLong_FromLong(2);
    k->shape_1 = PyLong_FromLong(1);
    k->shape_4 = PyLong_FromLong(4);
    k->shape_3 = PyLong_FromLong(3);
    k->shape_ref = Py_BuildValue("(ii)", 3, 2);
    if (!k->shape_2 || !k->shape_1 || !k->shape_4 || !k->shape_3 || !k->shape_ref) {
        Py_DECREF(k);
        return NULL;
    }
    return (PyObject *)k;
}

static void UnicycleKernel_dealloc(UnicycleKernel *k) {
    Py_XDECREF(k->shape_2);
    Py_XDECREF(k->shape_1);
    Py_XDECREF(k->shape_4);
    Py_XDECREF(k->shape_3);
    Py_XDECREF(k->shape_ref);
    Py_TYPE(k)->tp_free((PyObject *)k);
}

static PyObject *UnicycleKernel_set_gains(UnicycleKernel *k, PyObject *const *args,
                                          Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "set_gains(gains8, kd_bar)");
        return NULL;
    }
    double kd_bar = PyFloat_AsDouble(args[1]), g[8];
    if (PyErr_Occurred() || copy_values(args[0], g, 8, "gains (UnicycleGains.flat)") != 0)
        return NULL;
    memcpy(k->k, g, sizeof g);
    k->kd_bar = kd_bar;
    Py_RETURN_NONE;
}

/* set_reference(kind, figures, origin): kind 1 circle (cx, cy, radius, omega, phase), 2 figure
 * eight (cx, cy, a, b, omega, phase), 3 straight line (x0, y0, vx, vy); 0 none */
static PyObject *UnicycleKernel_set_reference(UnicycleKernel *k, PyObject *const *args,
                                              Py_ssize_t nargs) {
    static const Py_ssize_t count[] = {0, 5, 6, 4};
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "set_reference(kind, figures, origin)");
        return NULL;
    }
    const long kind = PyLong_AsLong(args[0]);
    const double origin = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred()) return NULL;
    if (kind < REF_NONE || kind > REF_LINE) {
        PyErr_Format(PyExc_ValueError, "reference kind %ld is not 0-3", kind);
        return NULL;
    }
    double p[6] = {0};
    if (kind != REF_NONE && copy_values(args[1], p, count[kind], "reference figures") != 0)
        return NULL;
    memcpy(k->ref, p, sizeof p);
    k->ref_kind = (int)kind;
    k->origin = origin;
    Py_RETURN_NONE;
}

static int unicycle_ready(const UnicycleKernel *k) {
    if (k->ref_kind != REF_NONE) return 1;
    PyErr_SetString(PyExc_RuntimeError, "the unicycle kernel has no reference to follow");
    return 0;
}

/* law(t, x1, x2, x3, xi) -> (u, xi_dot, error, reference, flags) */
static PyObject *UnicycleKernel_law(UnicycleKernel *k, PyObject *const *args, Py_ssize_t nargs) {
    double v[5];
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "law(t, x1, x2, x3, xi)");
        return NULL;
    }
    if (floats_of(args, 5, v) != 0 || !unicycle_ready(k)) return NULL;
    UnicycleLaw o;
    unicycle_law(k, v[0], v[1], v[2], v[3], v[4], &o);
    return unicycle_outputs(k, &o);
}

/* the closed-loop rates at a stage: (42) under the law's command [+ d], and ξ̇ */
static void unicycle_rate(const double *x, double u1, double u2, const double *d, double *dx) {
    dx[0] = cos(x[2]) * u1;
    dx[1] = sin(x[2]) * u1;
    dx[2] = u2;
    if (d)
        for (int i = 0; i < 3; i++) dx[i] = dx[i] + d[i];
}

static void unicycle_stage(const void *kernel, double t, const double *x, const double *xi,
                           const double *d, double *dx, double *m) {
    UnicycleLaw o;
    unicycle_law(kernel, t, x[0], x[1], x[2], xi[0], &o);
    unicycle_rate(x, o.u1, o.u2, d, dx);
    m[0] = o.xi_dot;
}

/* held(t, x1, x2, x3, xi, h, stages, d, u1, u2, xi_dot) -> (x_h, u, xi_dot, error, reference,
 * flags): rk_floats from the law at t (its u and xi_dot given), ξ_h clamped
 * (_clamp), then the law at (t + h, x_h, ξ_h) */
static PyObject *UnicycleKernel_held(UnicycleKernel *k, PyObject *const *args,
                                     Py_ssize_t nargs) {
    if (nargs != 11) {
        PyErr_SetString(PyExc_TypeError,
                        "held(t, x1, x2, x3, xi, h, stages, d, u1, u2, xi_dot)");
        return NULL;
    }
    double v[6], w[3], dd[3], *d = NULL;
    if (floats_of(args, 6, v) != 0 || floats_of(args + 8, 3, w) != 0 || !unicycle_ready(k))
        return NULL;
    const long stages = rk_stages(args[6]);
    if (stages < 0) return NULL;
    if (args[7] != Py_None) {
        if (copy_values(args[7], dd, 3, "d (the model correction)") != 0) return NULL;
        d = dd;
    }
    const double t = v[0], x[3] = {v[1], v[2], v[3]}, xi = v[4], h = v[5], m1 = w[2];
    double k1[3], xh[3], xih;
    unicycle_rate(x, w[0], w[1], d, k1);
    rk_step(k, unicycle_stage, 3, 1, t, x, &xi, h, (int)stages, d, k1, &m1, xh, &xih);
    /* _clamp: σ min(max(σ ξ, ξ_min), max_speed), as Python's max and min pick */
    double sx = k->sigma * xih;
    if (k->xi_lo > sx) sx = k->xi_lo;
    if (k->xi_hi < sx) sx = k->xi_hi;
    xih = k->sigma * sx;
    UnicycleLaw o;
    unicycle_law(k, t + h, xh[0], xh[1], xh[2], xih, &o);
    double *ax;
    PyObject *axh = new_array(k->shape_3, &ax);
    if (!axh) return NULL;
    memcpy(ax, xh, sizeof xh);
    return held_result(axh, unicycle_outputs(k, &o));
}

static PyMethodDef UnicycleKernel_methods[] = {
    {"law", (PyCFunction)(void (*)(void))UnicycleKernel_law, METH_FASTCALL,
     "law(t, x1, x2, x3, xi) -> (u, xi_dot, error, reference, flags): "
     "UnicycleController._law at the reference's time t - origin"},
    {"held", (PyCFunction)(void (*)(void))UnicycleKernel_held, METH_FASTCALL,
     "held(t, x1, x2, x3, xi, h, stages, d, u1, u2, xi_dot) -> (x_h, u, xi_dot, error, "
     "reference, flags): the closed loop h ahead (rk_floats), then the law there"},
    {"set_gains", (PyCFunction)(void (*)(void))UnicycleKernel_set_gains, METH_FASTCALL,
     "set_gains(gains8, kd_bar)"},
    {"set_reference", (PyCFunction)(void (*)(void))UnicycleKernel_set_reference, METH_FASTCALL,
     "set_reference(kind, figures, origin): 1 circle, 2 figure eight, 3 line; 0 none"},
    {NULL, NULL, 0, NULL}};

static PyTypeObject UnicycleKernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "fblin_ros.laws._kernels.UnicycleKernel",
    .tp_doc = "The unicycle's DFL law (45)-(47) and its predictive hold (fblin_ros.laws.compiled)",
    .tp_basicsize = sizeof(UnicycleKernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = UnicycleKernel_new,
    .tp_dealloc = (destructor)UnicycleKernel_dealloc,
    .tp_methods = UnicycleKernel_methods,
};

/* ---- the planar UAV's snap control (fblin_ros.laws.planar_uav) ------------------------------ */
/* PlanarUAVKernel: the twin, the same operations in the same order (so the same bits), of
 * planar_uav_dfl_scalar — (56)-(57) with the thrust guard — with its planar reference's
 * derivatives up to the reference's order (Circle, FigureEight, StraightLine: their
 * `_derivative`), PlanarUAVController.evaluate's status, and closed_loop_held: the closed loop
 * h ahead by rk_floats' stages through the law and (48)-(49) under the model's actuator limits
 * plus the model correction d, then the law there at the compensator constrained. The Python
 * code stays the readable version and the fallback (another reference). */
#define HALF_PI 1.5707963267948966 /* 0.5 * math.pi, planar.py's _HALF_PI */

typedef struct {
    PyObject_HEAD
    double k[8];                    /* ChainGains.k flattened: k_y0..k_y3, k_z0..k_z3 */
    double m, J, g, tmin;           /* the law's model and its thrust guard */
    double u1_max, u2_max;          /* the limits the status reports against */
    double inv_m, inv_J, model_g;   /* the prediction model, (48)-(49) */
    double model_u1_max, model_u2_max;
    int clip;                       /* the prediction model applies its actuator limits */
    int ref_kind, order;
    double ref[6];
    PyObject *shape_2, *shape_6, *shape_8, *shape_ref;
} UAVKernel;

static PyObject *key_guard, *key_thrust_sat, *key_torque_sat, *key_inverted, *key_xi1;

/* row k of the reference's derivatives at t (planar.py's _derivative) */
static void planar_derivative(const UAVKernel *k, double t, int j, double *out) {
    const double *p = k->ref;
    if (k->ref_kind == REF_CIRCLE) { /* cx, cy, radius, omega, phase */
        const double th = p[3] * t + p[4] + j * HALF_PI;
        const double a = p[2] * pow(p[3], (double)j);
        const double b0 = j == 0 ? p[0] : 0.0, b1 = j == 0 ? p[1] : 0.0;
        out[0] = b0 + a * cos(th);
        out[1] = b1 + a * sin(th);
    } else if (k->ref_kind == REF_FIGURE_EIGHT) { /* cx, cy, a, b, omega, phase */
        const double th = p[4] * t + p[5], w = p[4];
        const double x = p[2] * pow(w, (double)j) * sin(th + j * HALF_PI);
        const double y = 0.5 * p[3] * pow(2.0 * w, (double)j) * sin(2.0 * th + j * HALF_PI);
        out[0] = j == 0 ? p[0] + x : x;
        out[1] = j == 0 ? p[1] + y : y;
    } else { /* REF_LINE: x0, y0, vx, vy */
        if (j == 0) {
            out[0] = p[0] + p[2] * t;
            out[1] = p[1] + p[3] * t;
        } else if (j == 1) {
            out[0] = p[2];
            out[1] = p[3];
        } else {
            out[0] = out[1] = 0.0;
        }
    }
}

typedef struct {
    double u1, u2, d1, d2, z[8];
    int guard;
} UAVLaw;

/* planar_uav_dfl_scalar(x, xi, yd[:5]) */
static void uav_law(const UAVKernel *k, const double *x, double xi1, double xi2,
                    const double *yd, UAVLaw *o) {
    const double *kk = k->k;
    const double m = k->m, x6 = x[5];
    const double s = sin(x[2]), c = cos(x[2]);
    const double im = 1.0 / m;
    const double a1 = -s * xi1 * im, a2 = c * xi1 * im - k->g;
    const double w = xi1 * x6;
    const double j1 = (-c * w - s * xi2) * im, j2 = (-s * w + c * xi2) * im;
    double *z = o->z;
    z[0] = x[0] - yd[0]; z[1] = x[1] - yd[1];
    z[2] = x[3] - yd[2]; z[3] = x[4] - yd[3];
    z[4] = a1 - yd[4]; z[5] = a2 - yd[5];
    z[6] = j1 - yd[6]; z[7] = j2 - yd[7];
    const double vy = yd[8] - (kk[0] * z[0] + kk[1] * z[2] + kk[2] * z[4] + kk[3] * z[6]);
    const double vz = yd[9] - (kk[4] * z[1] + kk[5] * z[3] + kk[6] * z[5] + kk[7] * z[7]);
    const double r1 = m * (c * vy + s * vz) + 2.0 * xi2 * x6;
    const double r2 = m * (-s * vy + c * vz) + w * x6;
    o->u1 = xi1;
    o->guard = xi1 <= k->tmin;
    if (o->guard) {
        o->u2 = -k->J / k->tmin * r1;
        o->d1 = xi2 > 0.0 ? xi2 : 0.0;
        o->d2 = (xi2 > 0.0 || r2 > 0.0) ? r2 : 0.0;
    } else {
        o->u2 = -k->J / xi1 * r1;
        o->d1 = xi2;
        o->d2 = r2;
    }
}

/* the reference rows 0..order at t into ref ((order + 1) x 2), then the law */
static void uav_evaluate(const UAVKernel *k, double t, const double *x, double xi1, double xi2,
                         double *ref, UAVLaw *o) {
    for (int j = 0; j <= k->order; j++) planar_derivative(k, t, j, ref + 2 * j);
    uav_law(k, x, xi1, xi2, ref, o);
}

/* (u, xi_dot, z, ref, status) as PlanarUAVController.evaluate returns them; `ref` is
 * the new reference array (a reference to it is taken) */
static PyObject *uav_outputs(const UAVKernel *k, const double *x, const UAVLaw *o,
                             PyObject *ref) {
    double *u, *xd, *z;
    PyObject *au = new_array(k->shape_2, &u), *axd = au ? new_array(k->shape_2, &xd) : NULL;
    PyObject *az = axd ? new_array(k->shape_8, &z) : NULL;
    PyObject *st = az ? PyDict_New() : NULL;
    PyObject *xi1 = st ? PyFloat_FromDouble(o->u1) : NULL;
    if (!xi1 || PyDict_SetItem(st, key_guard, o->guard ? Py_True : Py_False) ||
        PyDict_SetItem(st, key_thrust_sat,
                       !(0.0 <= o->u1 && o->u1 <= k->u1_max) ? Py_True : Py_False) ||
        PyDict_SetItem(st, key_torque_sat, !(fabs(o->u2) <= k->u2_max) ? Py_True : Py_False) ||
        PyDict_SetItem(st, key_inverted, cos(x[2]) < 0.0 ? Py_True : Py_False) ||
        PyDict_SetItem(st, key_xi1, xi1)) {
        Py_XDECREF(au); Py_XDECREF(axd); Py_XDECREF(az); Py_XDECREF(st); Py_XDECREF(xi1);
        return NULL;
    }
    Py_DECREF(xi1);
    u[0] = o->u1; u[1] = o->u2; xd[0] = o->d1; xd[1] = o->d2;
    memcpy(z, o->z, sizeof o->z);
    Py_INCREF(ref);
    return Py_BuildValue("(NNNNN)", au, axd, az, ref, st);
}

static PyObject *uav_ref_array(const UAVKernel *k, double **data) {
    return new_array(k->shape_ref, data);
}

/* PlanarUAVKernel(gains8, m, J, g, thrust_min, u1_max, u2_max) */
static PyObject *UAVKernel_new(PyTypeObject *type, PyObject *args, PyObject *kwds) {
    PyObject *gains;
    double m, J, g, tmin, u1_max, u2_max;
    static char *names[] = {"gains", "m", "J", "g", "thrust_min", "u1_max", "u2_max", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "Odddddd", names, &gains, &m, &J, &g, &tmin,
                                     &u1_max, &u2_max))
        return NULL;
    UAVKernel *k = (UAVKernel *)type->tp_alloc(type, 0);
    if (!k) return NULL;
    if (copy_values(gains, k->k, 8, "gains (ChainGains.k, 2 x 4)") != 0) {
        Py_DECREF(k);
        return NULL;
    }
    k->m = m; k->J = J; k->g = g; k->tmin = tmin; k->u1_max = u1_max; k->u2_max = u2_max;
    k->inv_m = 1.0 / m; k->inv_J = 1.0 / J; k->model_g = g;
    k->model_u1_max = u1_max; k->model_u2_max = u2_max; k->clip = 1;
    k->ref_kind = REF_NONE;
    k->order = 4;
    k->shape_2 = PyLong_FromLong(2);
    k->shape_6 = PyLong_FromLong(6);
    k->shape_8 = PyLong_FromLong(8);
    k->shape_ref = Py_BuildValue("(ii)", 5, 2);
    if (!k->shape_2 || !k->shape_6 || !k->shape_8 || !k->shape_ref) {
        Py_DECREF(k);
        return NULL;
    }
    return (PyObject *)k;
}

static void UAVKernel_dealloc(UAVKernel *k) {
    Py_XDECREF(k->shape_2);
    Py_XDECREF(k->shape_6);
    Py_XDECREF(k->shape_8);
    Py_XDECREF(k->shape_ref);
    Py_TYPE(k)->tp_free((PyObject *)k);
}

static PyObject *UAVKernel_set_gains(UAVKernel *k, PyObject *const *args, Py_ssize_t nargs) {
    double g[8];
    if (nargs != 1) {
        PyErr_SetString(PyExc_TypeError, "set_gains(gains8)");
        return NULL;
    }
    if (copy_values(args[0], g, 8, "gains (ChainGains.k, 2 x 4)") != 0) return NULL;
    memcpy(k->k, g, sizeof g);
    Py_RETURN_NONE;
}

/* set_model(m, J, g, u1_max, u2_max, clip): the prediction model's figures */
static PyObject *UAVKernel_set_model(UAVKernel *k, PyObject *const *args, Py_ssize_t nargs) {
    double v[5];
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "set_model(m, J, g, u1_max, u2_max, clip)");
        return NULL;
    }
    if (floats_of(args, 5, v) != 0) return NULL;
    const int clip = PyObject_IsTrue(args[5]);
    if (clip < 0) return NULL;
    k->inv_m = 1.0 / v[0]; k->inv_J = 1.0 / v[1]; k->model_g = v[2];
    k->model_u1_max = v[3]; k->model_u2_max = v[4]; k->clip = clip;
    Py_RETURN_NONE;
}

/* set_reference(kind, figures, order): as UnicycleKernel.set_reference (no time origin); order
 * >= 4, the rows of the reference returned */
static PyObject *UAVKernel_set_reference(UAVKernel *k, PyObject *const *args, Py_ssize_t nargs) {
    static const Py_ssize_t count[] = {0, 5, 6, 4};
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "set_reference(kind, figures, order)");
        return NULL;
    }
    const long kind = PyLong_AsLong(args[0]);
    if (kind == -1 && PyErr_Occurred()) return NULL;
    const long order = PyLong_AsLong(args[2]);
    if (order == -1 && PyErr_Occurred()) return NULL;
    if (kind < REF_NONE || kind > REF_LINE) {
        PyErr_Format(PyExc_ValueError, "reference kind %ld is not 0-3", kind);
        return NULL;
    }
    if (order < 4 || order > 32) {
        PyErr_Format(PyExc_ValueError, "reference order %ld outside 4-32", order);
        return NULL;
    }
    double p[6] = {0};
    if (kind != REF_NONE && copy_values(args[1], p, count[kind], "reference figures") != 0)
        return NULL;
    PyObject *shape = Py_BuildValue("(li)", order + 1, 2);
    if (!shape) return NULL;
    Py_SETREF(k->shape_ref, shape);
    memcpy(k->ref, p, sizeof p);
    k->ref_kind = (int)kind;
    k->order = (int)order;
    Py_RETURN_NONE;
}

static int uav_ready(const UAVKernel *k) {
    if (k->ref_kind != REF_NONE) return 1;
    PyErr_SetString(PyExc_RuntimeError, "the planar UAV kernel has no reference to follow");
    return 0;
}

/* law(t, x, xi) -> (u, xi_dot, z, reference, status) */
static PyObject *UAVKernel_law(UAVKernel *k, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "law(t, x, xi)");
        return NULL;
    }
    const double t = PyFloat_AsDouble(args[0]);
    double x[6], xi[2], *ref;
    if ((t == -1.0 && PyErr_Occurred()) || copy_values(args[1], x, 6, "x (6 states)") != 0 ||
        copy_values(args[2], xi, 2, "xi (2 values)") != 0 || !uav_ready(k))
        return NULL;
    PyObject *aref = uav_ref_array(k, &ref);
    if (!aref) return NULL;
    UAVLaw o;
    uav_evaluate(k, t, x, xi[0], xi[1], ref, &o);
    PyObject *out = uav_outputs(k, x, &o, aref);
    Py_DECREF(aref);
    return out;
}

/* the closed-loop rates at a stage: PlanarUAV.dynamics of PlanarUAV.clip_input(u) [+ d] */
static void uav_rate(const UAVKernel *k, const double *x, double u1, double u2, const double *d,
                     double *dx) {
    if (k->clip) { /* min(max(u, lo), hi) as Python picks; NaN passes */
        if (u1 == u1) {
            if (0.0 > u1) u1 = 0.0;
            if (k->model_u1_max < u1) u1 = k->model_u1_max;
        }
        if (u2 == u2) {
            if (-k->model_u2_max > u2) u2 = -k->model_u2_max;
            if (k->model_u2_max < u2) u2 = k->model_u2_max;
        }
    }
    const double a = u1 * k->inv_m, th = x[2];
    dx[0] = x[3]; dx[1] = x[4]; dx[2] = x[5];
    dx[3] = -sin(th) * a;
    dx[4] = cos(th) * a - k->model_g;
    dx[5] = u2 * k->inv_J;
    if (d)
        for (int i = 0; i < 6; i++) dx[i] = dx[i] + d[i];
}

static void uav_stage(const void *kernel, double t, const double *x, const double *xi,
                      const double *d, double *dx, double *m) {
    const UAVKernel *k = kernel;
    double ref[10];
    UAVLaw o;
    for (int j = 0; j <= 4; j++) planar_derivative(k, t, j, ref + 2 * j);
    uav_law(k, x, xi[0], xi[1], ref, &o);
    uav_rate(k, x, o.u1, o.u2, d, dx);
    m[0] = o.d1;
    m[1] = o.d2;
}

/* held(t, x, xi, h, stages, d, u, xi_dot) -> (x_h, u, xi_dot, z, reference, status):
 * rk_floats from the law at t (its u and xi_dot given), ξ_h constrained as
 * ThrustExtension.constrain_compensator, then the law at (t + h, x_h, ξ_h) */
static PyObject *UAVKernel_held(UAVKernel *k, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError, "held(t, x, xi, h, stages, d, u, xi_dot)");
        return NULL;
    }
    const double t = PyFloat_AsDouble(args[0]), h = PyFloat_AsDouble(args[3]);
    if (PyErr_Occurred()) return NULL;
    const long stages = rk_stages(args[4]);
    if (stages < 0) return NULL;
    double x[6], xi[2], u[2], m1[2], dd[6], *d = NULL;
    if (copy_values(args[1], x, 6, "x (6 states)") != 0 ||
        copy_values(args[2], xi, 2, "xi (2 values)") != 0 ||
        copy_values(args[6], u, 2, "u (2 values)") != 0 ||
        copy_values(args[7], m1, 2, "xi_dot (2 values)") != 0 || !uav_ready(k))
        return NULL;
    if (args[5] != Py_None) {
        if (copy_values(args[5], dd, 6, "d (the model correction)") != 0) return NULL;
        d = dd;
    }
    double k1[6], xh[6], xih[2];
    uav_rate(k, x, u[0], u[1], d, k1);
    rk_step(k, uav_stage, 6, 2, t, x, xi, h, (int)stages, d, k1, m1, xh, xih);
    if (xih[0] < k->tmin) { /* constrain_compensator */
        xih[0] = k->tmin;
        if (0.0 > xih[1]) xih[1] = 0.0;
    }
    double *ax, *ref;
    PyObject *axh = new_array(k->shape_6, &ax);
    PyObject *aref = axh ? uav_ref_array(k, &ref) : NULL;
    if (!aref) {
        Py_XDECREF(axh);
        return NULL;
    }
    memcpy(ax, xh, sizeof xh);
    UAVLaw o;
    uav_evaluate(k, t + h, xh, xih[0], xih[1], ref, &o);
    PyObject *law = uav_outputs(k, xh, &o, aref);
    Py_DECREF(aref);
    return held_result(axh, law);
}

static PyMethodDef UAVKernel_methods[] = {
    {"law", (PyCFunction)(void (*)(void))UAVKernel_law, METH_FASTCALL,
     "law(t, x, xi) -> (u, xi_dot, z, reference, status): PlanarUAVController.evaluate"},
    {"held", (PyCFunction)(void (*)(void))UAVKernel_held, METH_FASTCALL,
     "held(t, x, xi, h, stages, d, u, xi_dot) -> (x_h, u, xi_dot, z, reference, status): "
     "the closed loop h ahead (rk_floats), then the law there"},
    {"set_gains", (PyCFunction)(void (*)(void))UAVKernel_set_gains, METH_FASTCALL,
     "set_gains(gains8)"},
    {"set_model", (PyCFunction)(void (*)(void))UAVKernel_set_model, METH_FASTCALL,
     "set_model(m, J, g, u1_max, u2_max, clip): the prediction model"},
    {"set_reference", (PyCFunction)(void (*)(void))UAVKernel_set_reference, METH_FASTCALL,
     "set_reference(kind, figures, order): 1 circle, 2 figure eight, 3 line; 0 none"},
    {NULL, NULL, 0, NULL}};

static PyTypeObject UAVKernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "fblin_ros.laws._kernels.PlanarUAVKernel",
    .tp_doc = "The planar UAV's snap law (56)-(57) and its predictive hold "
              "(fblin_ros.laws.compiled)",
    .tp_basicsize = sizeof(UAVKernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = UAVKernel_new,
    .tp_dealloc = (destructor)UAVKernel_dealloc,
    .tp_methods = UAVKernel_methods,
};

/* ---- the predictive hold's arithmetic (fblin_ros.laws.hold) --------------------------------- */

/* hold_residual(x, x_prev, rate, dt, c, d, angles) -> the model correction after this state:
 * r = wrap(x − x_prev) / dt − rate on the angle components wrapped into [−π, π), then
 * d + c (r − d) (r itself for d None) — Hold._observe's numpy lines */
static PyObject *hold_residual(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "hold_residual(x, x_prev, rate, dt, c, d, angles)");
        return NULL;
    }
    Py_buffer bx, bp, br, bd;
    PyObject *hx, *hp, *hr, *hd = NULL, *out = NULL, *angles = NULL;
    int got_d = 0;
    if (view_of(args[0], &bx, &hx, 1, -1, "x") != 0) return NULL;
    const Py_ssize_t m = bx.len / 8;
    if (view_of(args[1], &bp, &hp, m, 0, "x_prev") != 0) goto rx;
    if (view_of(args[2], &br, &hr, m, 0, "rate") != 0) goto rp;
    const double dt = PyFloat_AsDouble(args[3]), c = PyFloat_AsDouble(args[4]);
    if (PyErr_Occurred()) goto rr;
    if (args[5] != Py_None) {
        if (view_of(args[5], &bd, &hd, m, 0, "d") != 0) goto rr;
        got_d = 1;
    }
    angles = PySequence_Fast(args[6], "angles must be a sequence of state indices");
    if (!angles) goto rd;
    const Py_ssize_t n_angles = PySequence_Fast_GET_SIZE(angles);
    int *index = PyMem_Malloc((n_angles ? n_angles : 1) * sizeof(int));
    if (!index) {
        PyErr_NoMemory();
        goto rd;
    }
    for (Py_ssize_t j = 0; j < n_angles; j++) {
        Py_ssize_t i = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(angles, j));
        if (i < 0 || i >= m) {
            if (!PyErr_Occurred())
                PyErr_Format(PyExc_IndexError, "angle index %zd outside the %zd states", i, m);
            PyMem_Free(index);
            goto rd;
        }
        index[j] = (int)i;
    }
    double *r;
    PyObject *shape = PyLong_FromSsize_t(m);
    out = shape ? new_array(shape, &r) : NULL;
    Py_XDECREF(shape);
    if (out)
        residual_into(m, bx.buf, bp.buf, br.buf, dt, c, got_d ? (const double *)bd.buf : NULL,
                      index, (int)n_angles, r);
    PyMem_Free(index);
rd:
    Py_XDECREF(angles);
    if (got_d) release(&bd, hd);
rr:
    release(&br, hr);
rp:
    release(&bp, hp);
rx:
    release(&bx, hx);
    return out;
}

/* hold_blend(u0, u, b) -> u0 + b (u − u0): the command at the hold's instant */
static PyObject *hold_blend(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "hold_blend(u0, u, b)");
        return NULL;
    }
    Py_buffer b0, b1;
    PyObject *h0, *h1, *out = NULL;
    if (view_of(args[0], &b0, &h0, 1, -1, "u0") != 0) return NULL;
    const Py_ssize_t m = b0.len / 8;
    if (view_of(args[1], &b1, &h1, m, 0, "u") != 0) {
        release(&b0, h0);
        return NULL;
    }
    const double b = PyFloat_AsDouble(args[2]);
    double *r;
    PyObject *shape = PyErr_Occurred() ? NULL : PyLong_FromSsize_t(m);
    if (shape) {
        out = new_array(shape, &r);
        Py_DECREF(shape);
    }
    if (out) blend_into(m, b0.buf, b1.buf, b, r);
    release(&b1, h1);
    release(&b0, h0);
    return out;
}

static PyMethodDef module_methods[] = {
    {"hold_residual", (PyCFunction)(void (*)(void))hold_residual, METH_FASTCALL,
     "hold_residual(x, x_prev, rate, dt, c, d, angles) -> d + c (r - d), r = wrap(x - x_prev) / "
     "dt - rate (r for d None): fblin_ros.laws.hold's model correction"},
    {"hold_blend", (PyCFunction)(void (*)(void))hold_blend, METH_FASTCALL,
     "hold_blend(u0, u, b) -> u0 + b (u - u0)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernels",
                                    "The laws' compiled kernels (fblin_ros.laws.compiled)", -1,
                                    module_methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernels(void) {
    PyObject *np = PyImport_ImportModule("numpy");
    if (!np) return NULL;
    np_empty = PyObject_GetAttrString(np, "empty");
    np_contiguous = PyObject_GetAttrString(np, "ascontiguousarray");
    Py_DECREF(np);
    as_float = Py_BuildValue("{ss}", "dtype", "float64");
    if (!np_empty || !np_contiguous || !as_float) return NULL;
    if (PyType_Ready(&KernelType) < 0 || PyType_Ready(&UnicycleKernelType) < 0 ||
        PyType_Ready(&UAVKernelType) < 0)
        return NULL;
    key_guard = PyUnicode_InternFromString("thrust_guard");
    key_thrust_sat = PyUnicode_InternFromString("thrust_saturated");
    key_torque_sat = PyUnicode_InternFromString("torque_saturated");
    key_inverted = PyUnicode_InternFromString("inverted");
    key_xi1 = PyUnicode_InternFromString("xi1");
    if (!key_guard || !key_thrust_sat || !key_torque_sat || !key_inverted || !key_xi1)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "ComputedTorqueKernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&UnicycleKernelType);
    if (PyModule_AddObject(m, "UnicycleKernel", (PyObject *)&UnicycleKernelType) < 0) {
        Py_DECREF(&UnicycleKernelType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&UAVKernelType);
    if (PyModule_AddObject(m, "PlanarUAVKernel", (PyObject *)&UAVKernelType) < 0) {
        Py_DECREF(&UAVKernelType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
