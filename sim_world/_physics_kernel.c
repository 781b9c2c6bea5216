/* `sim_world.physics.WorldSim.step`'s common case compiled: the move of a step in which no
 * body can reach an obstacle (its clearance is more than its arc) and no two bodies come
 * closer than they may. Numpy pays a few microseconds of fixed cost per call on arrays of one
 * element per robot, and that step made ~25 calls; the rest of the steps (a body near
 * something) still go through the numpy code.
 *
 * The numpy code's doubles bit for bit (tests/unit/test_physics_kernel.py): the same
 * operations in the same order, no fused multiply-adds (-ffp-contract=off), and sin, cos and
 * hypot from the C library, which numpy's float64 ufuncs call too on this platform.
 */
#include "../swarm/_kernel_buffers.h"
#include <float.h>
#include <math.h>

/* numpy's sinc: sin(pi x) / (pi x), pi x replaced by machine epsilon where it is 0. */
static double np_sinc(double x) {
    double y = M_PI * x;
    if (y == 0.0) y = DBL_EPSILON;
    return sin(y) / y;
}

/* numpy's float64 remainder (npy_divmod's mod): fmod, moved to the divisor's sign. */
static double np_mod(double a, double b) {
    double m = fmod(a, b);
    if (m != 0.0) {
        if ((b < 0) != (m < 0)) m += b;
    } else {
        m = copysign(0.0, b);
    }
    return m;
}

static PyObject *free_move(PyObject *self, PyObject *args) {
    Py_buffer b[9] = {0};
    double wheel_radius, half_axle, dt, body_r, lines;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*w*w*w*w*ddddd", &b[0], &b[1], &b[2], &b[3], &b[4],
                          &b[5], &b[6], &b[7], &b[8], &wheel_radius, &half_axle, &dt, &body_r,
                          &lines))
        return NULL;
    PyObject *result = NULL;
    double *v = NULL, *om = NULL; /* each robot's twist (eq. 6-7) */
    Py_ssize_t n = b[0].len / 24;
    if (b[0].len % 24) {
        PyErr_Format(PyExc_ValueError, "free_move: poses %zd bytes (24 a robot)", b[0].len);
        goto done;
    }
    if (!sized(&b[1], 2 * n, 8, "wheel") || !sized(&b[2], n, 1, "alive") ||
        !sized(&b[3], n, 8, "c0") || !sized(&b[4], 2 * n, 8, "remainder") ||
        !sized(&b[5], 3 * n, 8, "out_poses") || !sized(&b[6], 2 * n, 8, "out_ticks") ||
        !sized(&b[7], 2 * n, 8, "out_remainder") || !sized(&b[8], 2 * n, 8, "out_xy"))
        goto done;
    const double *pose = b[0].buf, *wheel_in = b[1].buf, *c0 = b[3].buf, *rem = b[4].buf;
    const unsigned char *alive = b[2].buf;
    double *out_pose = b[5].buf, *out_rem = b[7].buf, *xy = b[8].buf;
    long long *out_ticks = b[6].buf;
    v = PyMem_Malloc(2 * (n ? n : 1) * sizeof(double));
    if (v == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    om = v + n;
    int moving = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double wl = alive[i] ? wheel_in[2 * i] : 0.0, wr = alive[i] ? wheel_in[2 * i + 1] : 0.0;
        v[i] = wheel_radius * (wr + wl) / 2.0; /* eq. 6-7, as body_from_wheels */
        om[i] = wheel_radius * (wr - wl) / (2.0 * half_axle);
        double arc = fabs(v[i]) * dt;
        if (arc > 0.0 && c0[i] <= arc) goto declined; /* it may reach an obstacle */
        if (fabs(v[i]) > 0.0) moving = 1;
        /* the whole arc (eq. 2, exact), as _xy_at and unicycle_step with fraction 1 */
        double dth = om[i] * dt;
        double chord = v[i] * dt * np_sinc(dth / (2.0 * M_PI));
        double mid = pose[3 * i + 2] + dth / 2.0;
        xy[2 * i] = pose[3 * i] + chord * cos(mid);
        xy[2 * i + 1] = pose[3 * i + 1] + chord * sin(mid);
    }
    if (n >= 2 && moving) { /* no two bodies end closer than 2 r, or than they started */
        for (Py_ssize_t i = 0; i < n; i++)
            for (Py_ssize_t j = i + 1; j < n; j++) {
                double dx = xy[2 * i] - xy[2 * j], dy = xy[2 * i + 1] - xy[2 * j + 1];
                /* hypot(dx, dy) >= max(|dx|, |dy|): 2 r or more apart needs no more */
                if (fabs(dx) >= 2.0 * body_r || fabs(dy) >= 2.0 * body_r) continue;
                double d0 = hypot(pose[3 * i] - pose[3 * j], pose[3 * i + 1] - pose[3 * j + 1]);
                double allowed = 2.0 * body_r < d0 ? 2.0 * body_r : d0;
                if (hypot(dx, dy) < allowed) goto declined;
            }
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        double dth = om[i] * dt;
        out_pose[3 * i] = xy[2 * i];
        out_pose[3 * i + 1] = xy[2 * i + 1];
        out_pose[3 * i + 2] = M_PI - np_mod(M_PI - (pose[3 * i + 2] + dth), 2.0 * M_PI);
        for (int k = 0; k < 2; k++) { /* as wheel_travel_to_ticks */
            double w = alive[i] ? wheel_in[2 * i + k] : 0.0;
            double exact = w * dt * lines / (2.0 * M_PI) + rem[2 * i + k];
            double ticks = floor(exact);
            out_ticks[2 * i + k] = (long long)ticks;
            out_rem[2 * i + k] = exact - ticks;
        }
    }
    result = Py_True;
    Py_INCREF(result);
    goto done;
declined:
    result = Py_False;
    Py_INCREF(result);
done:
    PyMem_Free(v);
    release_all(b, 9);
    return result;
}

static PyMethodDef methods[] = {
    {"free_move", free_move, METH_VARARGS,
     "free_move(poses, wheel, alive, c0, remainder, out_poses, out_ticks, out_remainder, "
     "out_xy, wheel_radius, half_axle, dt, body_r, lines): the whole step's arcs, encoder "
     "ticks and remainders when no robot can reach an obstacle (clearance c0) or another "
     "body; False, with the outputs unspecified, when one may."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "_physics_kernel",
    .m_doc = "Compiled common case of the world's step.",
    .m_size = -1,
    .m_methods = methods,
};

PyMODINIT_FUNC PyInit__physics_kernel(void) { return PyModule_Create(&module); }
