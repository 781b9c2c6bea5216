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

static PyMethodDef methods[] = {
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
