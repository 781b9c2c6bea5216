/* `agents.avoidance.clearance_along` compiled: the smallest distance from each rolled-out
 * path to any obstacle point. A follower asks it every tick, and 75 paths at a time where the
 * command does not keep clear; in numpy that is ~10 calls of fixed cost on small arrays, or
 * temporaries of K * T * P doubles.
 *
 * The same arithmetic as the numpy code, dx * dx + dy * dy of the differences, with no
 * contraction into fused multiply-adds (-ffp-contract=off): the same doubles bit for bit
 * (tests/agents/test_avoidance.py).
 */
#include "../swarm/_kernel_buffers.h"
#include <math.h>

static PyObject *clearance_along(PyObject *self, PyObject *args) {
    Py_buffer out_b, path_b, pt_b;
    Py_ssize_t k_paths, t_steps;
    if (!PyArg_ParseTuple(args, "w*y*y*nn", &out_b, &path_b, &pt_b, &k_paths, &t_steps))
        return NULL;
    PyObject *result = NULL;
    if (k_paths < 0 || t_steps < 0 || out_b.len != 8 * k_paths ||
        path_b.len != 16 * k_paths * t_steps || pt_b.len % 16) {
        PyErr_Format(PyExc_ValueError,
                     "clearance_along: %zd paths of %zd steps need %zd and %zd bytes, got %zd "
                     "and %zd; points %zd bytes (16 a point)",
                     k_paths, t_steps, 8 * k_paths, 16 * k_paths * t_steps, out_b.len,
                     path_b.len, pt_b.len);
        goto done;
    }
    Py_ssize_t n_pts = pt_b.len / 16;
    const double *q = path_b.buf, *p = pt_b.buf;
    double *out = out_b.buf;
    for (Py_ssize_t k = 0; k < k_paths; k++) {
        double best = INFINITY;
        for (Py_ssize_t t = 0; t < t_steps; t++) {
            double qx = q[2 * (k * t_steps + t)], qy = q[2 * (k * t_steps + t) + 1];
            for (Py_ssize_t j = 0; j < n_pts; j++) {
                double dx = qx - p[2 * j], dy = qy - p[2 * j + 1];
                double d2 = dx * dx + dy * dy;
                if (d2 < best) best = d2;
            }
        }
        out[k] = sqrt(best);
    }
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&out_b);
    PyBuffer_Release(&path_b);
    PyBuffer_Release(&pt_b);
    return result;
}

/* `agents.avoidance.command_clearance` compiled: the command's own arc (v, w) held over
 * `times` (as `_one_arc` rolls it out), a scan's hits nearer than `bound` as robot-frame
 * points (range * beam unit vector), those within `reach` of the robot (|p|^2 < reach_sq),
 * and the smallest distance from the arc to any of them; inf if none. The numpy code's
 * arithmetic, step for step; sin and cos are the C library's, which numpy's float64 ufuncs
 * call too on this platform (tests/agents/test_avoidance.py holds them to one another). */
#define MAX_ARC_STEPS 256

static PyObject *command_clearance(PyObject *self, PyObject *args) {
    Py_buffer range_b, unit_b, time_b;
    Py_ssize_t itemsize;
    double bound, reach_sq, v, w;
    if (!PyArg_ParseTuple(args, "y*ny*ddddy*", &range_b, &itemsize, &unit_b, &bound,
                          &reach_sq, &v, &w, &time_b))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t beams = itemsize > 0 ? range_b.len / itemsize : -1;
    Py_ssize_t t_steps = time_b.len / 8;
    if ((itemsize != 4 && itemsize != 8) || range_b.len % itemsize ||
        unit_b.len != 16 * beams || time_b.len % 8 || t_steps > MAX_ARC_STEPS) {
        PyErr_Format(PyExc_ValueError,
                     "command_clearance: %zd bytes of ranges of %zd bytes each, %zd bytes of "
                     "unit vectors (16 a beam), %zd bytes of times (8 a step, at most %d)",
                     range_b.len, itemsize, unit_b.len, time_b.len, MAX_ARC_STEPS);
        goto done;
    }
    const double *u = unit_b.buf, *times = time_b.buf;
    double arc[2 * MAX_ARC_STEPS];
    for (Py_ssize_t t = 0; t < t_steps; t++) {
        if (fabs(w) < 1e-9) {
            arc[2 * t] = v * times[t];
            arc[2 * t + 1] = 0.0;
        } else {
            double th = w * times[t];
            arc[2 * t] = v * sin(th) / w;
            arc[2 * t + 1] = v * (1.0 - cos(th)) / w;
        }
    }
    double best = INFINITY;
    for (Py_ssize_t i = 0; i < beams; i++) {
        double r = itemsize == 4 ? (double)((const float *)range_b.buf)[i]
                                 : ((const double *)range_b.buf)[i];
        if (!(r < bound)) continue;
        double px = r * u[2 * i], py = r * u[2 * i + 1];
        if (!(px * px + py * py < reach_sq)) continue;
        for (Py_ssize_t t = 0; t < t_steps; t++) {
            double dx = arc[2 * t] - px, dy = arc[2 * t + 1] - py;
            double d2 = dx * dx + dy * dy;
            if (d2 < best) best = d2;
        }
    }
    result = PyFloat_FromDouble(sqrt(best));
done:
    PyBuffer_Release(&range_b);
    PyBuffer_Release(&unit_b);
    PyBuffer_Release(&time_b);
    return result;
}

static PyMethodDef methods[] = {
    {"command_clearance", command_clearance, METH_VARARGS,
     "command_clearance(ranges, itemsize, units, bound, reach_sq, v, w, times): the smallest "
     "distance from the arc of (v, w) at `times` to the scan's hits nearer than bound whose "
     "points lie within sqrt(reach_sq); inf if none."},
    {"clearance_along", clearance_along, METH_VARARGS,
     "clearance_along(out, paths, points, k, t): into out[k] the smallest distance from path "
     "k's t points (K, T, 2) to any of the points (P, 2); inf without points."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "_avoidance_kernel",
    .m_doc = "Compiled clearance of rolled-out paths.",
    .m_size = -1,
    .m_methods = methods,
};

PyMODINIT_FUNC PyInit__avoidance_kernel(void) { return PyModule_Create(&module); }
