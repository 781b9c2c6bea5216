/* `sim_world.lidar.LidarScene.cast` compiled, but for the inside test and the noise: per
 * (caster, primitive) pair, the beams of the angular interval the primitive subtends, each
 * tested exactly.
 *
 * It computes what the numpy code of lidar.py computes, operation for operation, in IEEE
 * double arithmetic with no contraction into fused multiply-adds (-ffp-contract=off), so a
 * range is bit for bit the one the numpy code gives (tests/unit/test_lidar.py). Only the
 * culls (which beams, which primitives a pair tests) use atan2, asin and hypot from the C
 * library, where numpy may use its own vectorised ones, a last bit apart: a beam one step
 * outside a primitive's angular interval cannot pass the exact test, so that changes no range,
 * except for a lidar on an obstacle's very surface (within ~1e-9 m), where beams pointing away
 * from it may read 0 in one and not the other.
 *
 * One call casts every lidar of a tick: the cell lists of lidar.py's grids, the exact distance
 * cull and the facing test, then each pair's beams. Arguments are C-contiguous buffers (numpy
 * arrays); `out` is updated in place.
 */
#include "../swarm/_kernel_buffers.h"
#include <math.h>
#include <stdint.h>
#include <string.h>

static const double TWO_PI = 6.283185307179586; /* 2.0 * math.pi */
static const double PI = 3.141592653589793;

/* numpy's float remainder (npy_divmod): the result has the sign of the divisor. */
static double py_mod(double a, double b) {
    double mod = fmod(a, b);
    if (mod != 0.0) {
        if ((b < 0) != (mod < 0)) mod += b;
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

typedef struct {
    double *out;
    const double *ch, *sh, *ca, *sa; /* cos, sin of the headings (N) and of the beam angles (B) */
    Py_ssize_t beams;
    double a0, step, u_eps;
    long long pad;
} Caster;

/* Beam index range [lo, hi] of the interval (start, width) seen from a caster of heading h,
 * for one of the two shifts (0, 2 pi) that cover an interval across the wrap. */
static void beam_range(const Caster *c, double start, double width, double h, double shift,
                       long long *lo, long long *hi) {
    double rel = py_mod(start - h - c->a0, TWO_PI);
    double fl = floor((rel - shift) / c->step), fu = floor((rel + width - shift) / c->step);
    if (!(isfinite(fl) && isfinite(fu))) { /* a NaN pose: no beam (a cast to integer is UB) */
        *lo = 0;
        *hi = -1;
        return;
    }
    long long l = (long long)fl - c->pad;
    long long u = (long long)fu + c->pad;
    long long b = (long long)c->beams;
    *lo = l < 0 ? 0 : (l > b ? b : l);
    *hi = u < -1 ? -1 : (u > b - 1 ? b - 1 : u);
}

/* Caster n against the edge (x0, y0)-(x1, y1): lidar.py's `_cast_segments` for one pair. */
static void cast_edge(const Caster *c, Py_ssize_t n, double ox, double oy, double h,
                      int inside, double range_m, const double *g) {
    double wx = g[0] - ox, wy = g[1] - oy;
    double ex = g[2] - g[0], ey = g[3] - g[1];
    double cwe = wx * ey - wy * ex; /* < 0: the edge faces the origin */
    double u = fmin(fmax(-(wx * ex + wy * ey) / (ex * ex + ey * ey), 0.0), 1.0);
    if (!(hypot(wx + u * ex, wy + u * ey) <= range_m)) return;
    if (!(cwe < 0.0 || inside)) return; /* facing away: hidden behind the facing edges */
    double phi0 = atan2(wy, wx), phi1 = atan2(wy + ey, wx + ex);
    double delta = py_mod(phi1 - phi0 + PI, TWO_PI) - PI;
    double start = delta >= 0.0 ? phi0 : phi1;
    double ch = c->ch[n], sh = c->sh[n];
    for (int wrap = 0; wrap < 2; wrap++) {
        long long lo, hi;
        beam_range(c, start, fabs(delta), h, wrap ? TWO_PI : 0.0, &lo, &hi);
        for (long long b = lo; b <= hi; b++) {
            Py_ssize_t flat = n * c->beams + (Py_ssize_t)b;
            double dx = ch * c->ca[b] - sh * c->sa[b];
            double dy = sh * c->ca[b] + ch * c->sa[b];
            double denom = dx * ey - dy * ex; /* cross(d, e) */
            double t = cwe / denom;
            double uu = (wx * dy - wy * dx) / denom;
            if (t >= 0.0 && uu >= -c->u_eps && uu <= 1.0 + c->u_eps && t < c->out[flat])
                c->out[flat] = t;
        }
    }
}

/* Caster n against the disc (cx, cy, r): lidar.py's `_cast_discs` for one pair. */
static void cast_disc(const Caster *c, Py_ssize_t n, double ox, double oy, double h, double cx,
                      double cy, double r) {
    double wx = cx - ox, wy = cy - oy;
    double d = hypot(wx, wy);
    int in = d <= r;
    double half = asin(fmin(r / fmax(d, 1e-300), 1.0));
    double start = in ? h + c->a0 : atan2(wy, wx) - half;
    double width = in ? TWO_PI : 2.0 * half;
    double cnear = wx * wx + wy * wy - r * r;
    double ch = c->ch[n], sh = c->sh[n];
    for (int wrap = 0; wrap < 2; wrap++) {
        long long lo, hi;
        beam_range(c, start, width, h, wrap ? TWO_PI : 0.0, &lo, &hi);
        for (long long b = lo; b <= hi; b++) {
            Py_ssize_t flat = n * c->beams + (Py_ssize_t)b;
            double dx = ch * c->ca[b] - sh * c->sa[b];
            double dy = sh * c->ca[b] + ch * c->sa[b];
            double tc = wx * dx + wy * dy; /* the centre's projection on the beam */
            double dsc = tc * tc - cnear;
            if (!(dsc >= 0.0)) continue;
            double sq = sqrt(dsc);
            double t = tc - sq;
            if (!(t >= 0.0)) t = tc + sq; /* origin inside the disc: the exit point */
            if (t >= 0.0 && t < c->out[flat]) c->out[flat] = t;
        }
    }
}

/* A cell list of lidar.py's `_Grid`: the row of the cell of (x, y), the empty one outside. */
static const int32_t *cell_list(const int32_t *table, Py_ssize_t k, double gx, double gy,
                                Py_ssize_t nx, Py_ssize_t ny, double cell_m, double x,
                                double y) {
    double fi = floor((x - gx) / cell_m), fj = floor((y - gy) / cell_m);
    Py_ssize_t row = nx * ny;
    if (fi >= 0 && fi < (double)nx && fj >= 0 && fj < (double)ny)
        row = (Py_ssize_t)fi * ny + (Py_ssize_t)fj;
    return table + row * k;
}

#define N_BUF 15

static PyObject *cast(PyObject *self, PyObject *args) {
    Py_buffer b[N_BUF];
    Py_ssize_t n_cast, beams, seg_nx, seg_ny, seg_k, circ_nx, circ_ny, circ_k;
    double range_m, a0, step, u_eps, cell_m, seg_gx, seg_gy, circ_gx, circ_gy;
    long long pad;
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "w*y*y*y*y*y*y*y*y*y*y*y*y*y*y*nnddddLdddnnnddnnn", &b[0],
                          &b[1], &b[2], &b[3], &b[4], &b[5], &b[6], &b[7], &b[8], &b[9], &b[10],
                          &b[11], &b[12], &b[13], &b[14], &n_cast, &beams, &range_m, &a0,
                          &step, &u_eps, &pad, &cell_m, &seg_gx, &seg_gy, &seg_nx, &seg_ny,
                          &seg_k, &circ_gx, &circ_gy, &circ_nx, &circ_ny, &circ_k))
        return NULL;
    PyObject *result = NULL;
    Py_buffer *out = &b[0], *o = &b[1], *hd = &b[2], *ch = &b[3], *sh = &b[4], *ca = &b[5],
              *sa = &b[6], *inside = &b[7], *seg = &b[8], *seg_t = &b[9], *circ = &b[10],
              *circ_t = &b[11], *bxy = &b[12], *br = &b[13], *me = &b[14];
    Py_ssize_t n_seg = seg->len / 32, n_circ = circ->len / 24, n_body = br->len / 8;
    if (!sized(out, n_cast * beams, 8, "out") || !sized(o, 2 * n_cast, 8, "origins") ||
        !sized(hd, n_cast, 8, "headings") || !sized(ch, n_cast, 8, "cos_h") ||
        !sized(sh, n_cast, 8, "sin_h") || !sized(ca, beams, 8, "cos_a") ||
        !sized(sa, beams, 8, "sin_a") || !sized(inside, n_cast, 1, "inside") ||
        !sized(seg, n_seg, 32, "segments") ||
        !sized(seg_t, (seg_nx * seg_ny + 1) * seg_k, 4, "segment grid") ||
        !sized(circ, n_circ, 24, "circles") ||
        !sized(circ_t, (circ_nx * circ_ny + 1) * circ_k, 4, "circle grid") ||
        !sized(bxy, 2 * n_body, 8, "bodies_xy") || !sized(me, n_cast, 8, "self_index"))
        goto done;
    Caster c = {out->buf, ch->buf, sh->buf, ca->buf, sa->buf, beams, a0, step, u_eps, pad};
    const double *op = o->buf, *hp = hd->buf, *sp = seg->buf, *cp = circ->buf,
                 *bp = bxy->buf, *brp = br->buf;
    const int64_t *mep = me->buf;
    const uint8_t *inp = inside->buf;
    for (Py_ssize_t n = 0; n < n_cast; n++) {
        double ox = op[2 * n], oy = op[2 * n + 1], h = hp[n];
        const int32_t *cand = cell_list(seg_t->buf, seg_k, seg_gx, seg_gy, seg_nx, seg_ny,
                                        cell_m, ox, oy);
        for (Py_ssize_t k = 0; k < seg_k; k++) {
            int32_t s = cand[k];
            if (s < 0) continue;
            if (s >= n_seg) {
                PyErr_Format(PyExc_ValueError, "segment grid names segment %d", (int)s);
                goto done;
            }
            cast_edge(&c, n, ox, oy, h, inp[n], range_m, sp + 4 * (Py_ssize_t)s);
        }
        cand = cell_list(circ_t->buf, circ_k, circ_gx, circ_gy, circ_nx, circ_ny, cell_m, ox,
                         oy);
        for (Py_ssize_t k = 0; k < circ_k; k++) {
            int32_t s = cand[k];
            if (s < 0) continue;
            if (s >= n_circ) {
                PyErr_Format(PyExc_ValueError, "circle grid names circle %d", (int)s);
                goto done;
            }
            const double *g = cp + 3 * (Py_ssize_t)s;
            if (hypot(g[0] - ox, g[1] - oy) - g[2] <= range_m)
                cast_disc(&c, n, ox, oy, h, g[0], g[1], g[2]);
        }
        for (Py_ssize_t j = 0; j < n_body; j++) {
            if (j == mep[n]) continue; /* its own body */
            double bx = bp[2 * j], by = bp[2 * j + 1];
            if (hypot(bx - ox, by - oy) - brp[j] <= range_m)
                cast_disc(&c, n, ox, oy, h, bx, by, brp[j]);
        }
    }
    result = Py_None;
    Py_INCREF(result);
done:
    release_all(b, N_BUF);
    return result;
}

/* GEOS's Distance::pointToSegment, operation for operation (its CoordinateXY::distance is
 * sqrt(dx * dx + dy * dy)): the distance shapely.distance returns is the least of these. */
static double point_to_segment(double px, double py, const double *s) {
    double ax = s[0], ay = s[1], bx = s[2], by = s[3];
    if (ax == bx && ay == by) return sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay));
    double len2 = (bx - ax) * (bx - ax) + (by - ay) * (by - ay);
    double r = ((px - ax) * (bx - ax) + (py - ay) * (by - ay)) / len2;
    if (r <= 0.0) return sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay));
    if (r >= 1.0) return sqrt((px - bx) * (px - bx) + (py - by) * (py - by));
    double s_ = ((ay - py) * (bx - ax) - (ax - px) * (by - ay)) / len2;
    return fabs(s_) * sqrt(len2);
}

static PyObject *signed_distance(PyObject *self, PyObject *args) {
    Py_buffer b[5] = {0};
    double margin;
    if (!PyArg_ParseTuple(args, "w*w*y*y*y*d", &b[0], &b[1], &b[2], &b[3], &b[4], &margin))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = b[2].len / 16, n_seg = b[3].len / 32, n_circ = b[4].len / 24;
    if (b[2].len % 16 || b[3].len % 32 || b[4].len % 24 || !sized(&b[0], n, 8, "out") ||
        !sized(&b[1], n, 1, "unsure"))
        goto done;
    double *out = b[0].buf;
    unsigned char *unsure = b[1].buf;
    const double *xy = b[2].buf, *seg = b[3].buf, *circ = b[4].buf;
    Py_ssize_t n_unsure = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double px = xy[2 * i], py = xy[2 * i + 1];
        double best = INFINITY;
        unsure[i] = 0;
        if (n_seg) {
            double d = INFINITY;
            int crossings = 0;
            for (Py_ssize_t k = 0; k < n_seg; k++) {
                const double *s = seg + 4 * k;
                double dk = point_to_segment(px, py, s);
                if (dk < d) d = dk;
                /* Even-odd crossings of the ray towards +x: inside the union. Trusted only
                 * farther than `margin` (plus 1e-12 of the point's own coordinates) from the
                 * boundary, since the crossing's x is a few ulps off; nearer, the caller asks
                 * GEOS. */
                if ((s[1] > py) != (s[3] > py)) {
                    double x_at = s[0] + (py - s[1]) * (s[2] - s[0]) / (s[3] - s[1]);
                    if (px < x_at) crossings ^= 1;
                }
            }
            if (!(d > margin + 1e-12 * (fabs(px) + fabs(py)))) {
                unsure[i] = 1;
                n_unsure++;
            }
            best = crossings ? -d : d;
        }
        if (n_circ) {
            double cm = INFINITY;
            for (Py_ssize_t k = 0; k < n_circ; k++) {
                const double *c = circ + 3 * k;
                double dk = hypot(px - c[0], py - c[1]) - c[2];
                if (dk < cm) cm = dk;
            }
            if (cm < best) best = cm;
        }
        out[i] = best;
    }
    result = PyLong_FromSsize_t(n_unsure);
done:
    release_all(b, 5);
    return result;
}

static PyMethodDef methods[] = {
    {"cast", cast, METH_VARARGS,
     "cast(out, origins, headings, cos_h, sin_h, cos_a, sin_a, inside, segments, segment_grid, "
     "circles, circle_grid, bodies_xy, bodies_r, self_index, n_cast, beams, range_m, a0, step, "
     "u_eps, pad, cell_m, seg_gx, seg_gy, seg_nx, seg_ny, seg_k, circ_gx, circ_gy, circ_nx, "
     "circ_ny, circ_k): every hit into `out` (N * beams ranges, range_m where nothing is hit)."},
    {"signed_distance", signed_distance, METH_VARARGS,
     "signed_distance(out, unsure, xy, segments, circles, margin): into out the signed "
     "distance from each point to the union whose boundary is `segments` (x0, y0, x1, y1), "
     "negative inside, and to the discs `circles` (cx, cy, r); unsure[i] = 1 where the point "
     "is within `margin` (+ 1e-12 (|x| + |y|)) of the boundary and the sign must be asked of "
     "GEOS. Returns how many are unsure."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "_lidar_kernel",
    .m_doc = "Compiled narrow phase of the lidar cast, and the scene's signed distance.",
    .m_size = -1,
    .m_methods = methods,
};

PyMODINIT_FUNC PyInit__lidar_kernel(void) { return PyModule_Create(&module); }
