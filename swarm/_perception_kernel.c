/* The front of `swarm.perception.measure_passage`, compiled: a scan's hits as world points
 * (eq. 1, 25-27), the hits on known robots set aside, the points in the path frame, which of
 * them lie in the look-ahead window, and where consecutive hits break into clusters (eq.
 * 28-29). The leader does this every tick over its whole scan; in numpy it was ~30 calls of
 * fixed cost on arrays of a hundred or two hits.
 *
 * Each value is computed as the numpy code computes it, operation for operation, with no
 * contraction into fused multiply-adds (-ffp-contract=off); sines and cosines come from the
 * caller, distances from hypot as numpy's np.hypot takes them. tests/unit/test_perception.py
 * compares the two bit for bit.
 */
#include "_kernel_buffers.h"
#include <math.h>
#include <stdint.h>
#include <string.h>

#define N_BUF 10

static PyObject *scan_front(PyObject *self, PyObject *args) {
    Py_buffer b[N_BUF];
    double hit_below, px, py, c, s, ignore_r, fc, fs, look_ahead, band, gap;
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "y*y*y*y*dddddddddddw*w*w*w*w*w*", &b[0], &b[1], &b[2], &b[3],
                          &hit_below, &px, &py, &c, &s, &ignore_r, &fc, &fs, &look_ahead, &band,
                          &gap, &b[4], &b[5], &b[6], &b[7], &b[8], &b[9]))
        return NULL;
    PyObject *result = NULL;
    Py_buffer *ranges = &b[0], *ux = &b[1], *uy = &b[2], *others = &b[3];
    Py_ssize_t beams = ranges->len / 8, n_others = others->len / 16;
    if (!sized(ranges, beams, 8, "ranges") || !sized(ux, beams, 8, "unit_x") ||
        !sized(uy, beams, 8, "unit_y") || !sized(others, n_others, 16, "others") ||
        !sized(&b[4], 2 * beams, 8, "out points") || !sized(&b[5], beams, 8, "out beams") ||
        !sized(&b[6], beams, 8, "out hidden") || !sized(&b[7], 2 * beams, 8, "out local") ||
        !sized(&b[8], beams, 1, "out inside") || !sized(&b[9], beams, 8, "out cuts"))
        goto done;
    const double *r = ranges->buf, *uxp = ux->buf, *uyp = uy->buf, *op = others->buf;
    double *pts = b[4].buf, *local = b[7].buf;
    int64_t *idx = b[5].buf, *hidden = b[6].buf, *cuts = b[9].buf;
    uint8_t *inside = b[8].buf;
    Py_ssize_t k = 0, n_hidden = 0, n_cuts = 0;
    for (Py_ssize_t i = 0; i < beams; i++) {
        double ri = r[i];
        if (!(isfinite(ri) && ri > 0.0 && ri < hit_below)) continue; /* hit nothing */
        double lx = ri * uxp[i], ly = ri * uyp[i];
        double x = px + lx * c - ly * s, y = py + lx * s + ly * c; /* robot_to_world */
        int far = 1;
        for (Py_ssize_t j = 0; j < n_others && far; j++)
            far = hypot(x - op[2 * j], y - op[2 * j + 1]) > ignore_r;
        if (!far) {
            hidden[n_hidden++] = i; /* a known robot: what lies behind it is unseen */
            continue;
        }
        pts[2 * k] = x;
        pts[2 * k + 1] = y;
        idx[k] = i;
        double dx = x - px, dy = y - py; /* world_to_robot, in the path frame */
        double fx = fc * dx + fs * dy, fy = -fs * dx + fc * dy;
        local[2 * k] = fx;
        local[2 * k + 1] = fy;
        inside[k] = fx > 0.0 && fx < look_ahead && fabs(fy) < band;
        if (k > 0 && hypot(x - pts[2 * k - 2], y - pts[2 * k - 1]) >= gap) cuts[n_cuts++] = k;
        k++;
    }
    result = Py_BuildValue("nnn", k, n_hidden, n_cuts);
done:
    release_all(b, N_BUF);
    return result;
}

/* `swarm.perception._extent`'s all-pairs branch: the largest distance between two of the
 * points, hypot(xi - xj, yi - yj) as pairwise_distances takes it (a pair's two orders give
 * the same double, and a point's distance to itself is 0, so the upper triangle is all). */
static PyObject *extent(PyObject *self, PyObject *args) {
    Py_buffer pt_b;
    if (!PyArg_ParseTuple(args, "y*", &pt_b)) return NULL;
    PyObject *result = NULL;
    if (pt_b.len % 16) {
        PyErr_Format(PyExc_ValueError, "extent: points %zd bytes (16 a point)", pt_b.len);
        goto done;
    }
    Py_ssize_t n = pt_b.len / 16;
    const double *p = pt_b.buf;
    double best = 0.0;
    for (Py_ssize_t i = 0; i < n; i++)
        for (Py_ssize_t j = i + 1; j < n; j++) {
            double d = hypot(p[2 * i] - p[2 * j], p[2 * i + 1] - p[2 * j + 1]);
            if (d > best) best = d;
        }
    result = PyFloat_FromDouble(best);
done:
    PyBuffer_Release(&pt_b);
    return result;
}

static PyMethodDef methods[] = {
    {"extent", extent, METH_VARARGS,
     "extent(points): the largest distance between two of the (n, 2) points; 0 below two."},
    {"scan_front", scan_front, METH_VARARGS,
     "scan_front(ranges, unit_x, unit_y, others, hit_below, x, y, cos, sin, ignore_r, "
     "path_cos, path_sin, look_ahead, band, gap, out_points, out_beams, out_hidden, out_local, "
     "out_inside, out_cuts) -> (hits kept, hits hidden, cuts)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "_perception_kernel",
    .m_doc = "Compiled front of the passage measurement.",
    .m_size = -1,
    .m_methods = methods,
};

PyMODINIT_FUNC PyInit__perception_kernel(void) { return PyModule_Create(&module); }
