/* The codec of the three messages every tick carries (PoseMsg, CmdMsg, SensorsMsg),
 * compiled: `swarm.messages.decode` and `encode` ask here first and run their own Python
 * code on whatever this declines.
 *
 * A tick decodes ~25 of these messages over the processes of a mission, each through a
 * msgpack map, a dozen validating calls and a frozen dataclass's __init__: ~6 us warm, and
 * 3 to 5 times that on the shared cores' cold caches, where a few hundred bytes of C parse
 * the same payload.
 *
 * Only the one shape our encoder writes is taken: a map of fixstr keys, exactly the
 * message's fields plus "v" == 1 and "type", each once, ints as msgpack ints, reals as
 * float64 or float32, nothing after the map. Every value is checked as the Python decoder
 * checks it (the same bounds); anything else at all (a missing or unknown key, an int where a
 * real goes, a bad value, another encoding) returns None and the Python decoder decides,
 * raising the DecodeError that names the field. So what this accepts, the Python decoder
 * accepts too, to the same message (tests/unit/test_wire_kernel.py holds it to that).
 *
 * The encoder writes the bytes msgpack.packb writes for the map `encode` builds (the same
 * fields in the same order, each value in the same format: the smallest int format, float64,
 * fixstr keys); a field of another type than the message's (a numpy int, a scan that is not
 * 1-D little-endian float32...) it leaves to the Python encoder, which converts it.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define MAX_PAYLOAD_BYTES (4 * 1024 * 1024) /* swarm.messages.MAX_PAYLOAD_BYTES */
#define MAX_BEAMS 100000                    /* swarm.messages.MAX_BEAMS */
#define NRID_MAX 65535
#define MAX_FIELDS 12

typedef enum { F_INT, F_REAL, F_ROLE, F_RANGES } kind_t;

typedef struct {
    const char *key;  /* on the wire */
    const char *attr; /* on the dataclass */
    kind_t kind;
    int64_t lo, hi; /* F_INT: the closed range */
    double real_lo; /* F_REAL: the value must be >= this (and finite) */
} field_t;

typedef struct {
    const char *type_name; /* the "type" value */
    int n_fields;
    field_t fields[MAX_FIELDS];
    PyObject *cls;                /* the dataclass (set by `bind`) */
    PyObject *attrs[MAX_FIELDS];  /* interned attribute names */
} message_t;

#define ANY_INT INT64_MIN, INT64_MAX, 0.0
#define COUNTER 0, INT64_MAX, 0.0
#define NRID 1, NRID_MAX, 0.0
#define REAL 0, 0, -INFINITY
#define NONE 0, 0, 0.0

static message_t messages[3] = {
    {"pose",
     12,
     {{"nrid", "nrid", F_INT, NRID},
      {"seq", "seq", F_INT, COUNTER},
      {"t", "t", F_REAL, REAL},
      {"x", "x", F_REAL, REAL},
      {"y", "y", F_REAL, REAL},
      {"theta", "theta", F_REAL, REAL},
      {"vel", "v", F_REAL, REAL},
      {"omega", "omega", F_REAL, REAL},
      {"role", "role", F_ROLE, NONE},
      {"leader", "leader", F_INT, 0, NRID_MAX, 0.0},
      {"epoch", "epoch", F_INT, COUNTER},
      {"error", "error", F_REAL, 0, 0, 0.0}}},
    {"cmd",
     5,
     {{"nrid", "nrid", F_INT, NRID},
      {"seq", "seq", F_INT, COUNTER},
      {"tick", "tick", F_INT, COUNTER},
      {"w_left", "w_left", F_REAL, REAL},
      {"w_right", "w_right", F_REAL, REAL}}},
    {"sensors",
     8,
     {{"nrid", "nrid", F_INT, NRID},
      {"tick", "tick", F_INT, COUNTER},
      {"t", "t", F_REAL, REAL},
      {"ticks_left", "ticks_left", F_INT, ANY_INT},
      {"ticks_right", "ticks_right", F_INT, ANY_INT},
      {"ranges", "ranges", F_RANGES, NONE},
      {"count_left", "count_left", F_INT, ANY_INT},
      {"count_right", "count_right", F_INT, ANY_INT}}},
};

static PyObject *roles[2];            /* "leader", "follower" (swarm.messages.ROLES) */
static PyObject *ranges_from = NULL;  /* bytes -> read-only float32 array */
static PyObject *empty_tuple = NULL;

typedef struct {
    const uint8_t *p, *end;
} reader_t;

static uint64_t be(const uint8_t *p, int n) {
    uint64_t v = 0;
    for (int i = 0; i < n; i++) v = (v << 8) | p[i];
    return v;
}

/* 1 and the bytes of a str (fixstr, str 8/16/32), else 0. */
static int read_str(reader_t *r, const uint8_t **s, Py_ssize_t *n) {
    if (r->p >= r->end) return 0;
    uint8_t c = *r->p++;
    int width = 0;
    if ((c & 0xe0) == 0xa0) {
        *n = c & 0x1f;
    } else {
        if (c == 0xd9) width = 1;
        else if (c == 0xda) width = 2;
        else if (c == 0xdb) width = 4;
        else return 0;
        if (r->end - r->p < width) return 0;
        *n = (Py_ssize_t)be(r->p, width);
        r->p += width;
    }
    if (r->end - r->p < *n) return 0;
    *s = r->p;
    r->p += *n;
    return 1;
}

/* 1 and an int in int64 (any msgpack int encoding), else 0 (not an int, or above int64). */
static int read_int(reader_t *r, int64_t *v) {
    if (r->p >= r->end) return 0;
    uint8_t c = *r->p++;
    if (c <= 0x7f) { *v = c; return 1; }
    if (c >= 0xe0) { *v = (int8_t)c; return 1; }
    int width;
    int is_signed;
    switch (c) {
        case 0xcc: width = 1; is_signed = 0; break;
        case 0xcd: width = 2; is_signed = 0; break;
        case 0xce: width = 4; is_signed = 0; break;
        case 0xcf: width = 8; is_signed = 0; break;
        case 0xd0: width = 1; is_signed = 1; break;
        case 0xd1: width = 2; is_signed = 1; break;
        case 0xd2: width = 4; is_signed = 1; break;
        case 0xd3: width = 8; is_signed = 1; break;
        default: return 0;
    }
    if (r->end - r->p < width) return 0;
    uint64_t u = be(r->p, width);
    r->p += width;
    if (!is_signed) {
        if (u > (uint64_t)INT64_MAX) return 0;
        *v = (int64_t)u;
    } else {
        int shift = 64 - 8 * width; /* sign-extend */
        *v = (int64_t)(u << shift) >> shift;
    }
    return 1;
}

/* 1 and a float64 or float32 as a double, else 0 (ints are left to the Python decoder). */
static int read_real(reader_t *r, double *v) {
    if (r->p >= r->end) return 0;
    uint8_t c = *r->p++;
    if (c == 0xcb) {
        if (r->end - r->p < 8) return 0;
        uint64_t u = be(r->p, 8);
        memcpy(v, &u, 8);
        r->p += 8;
        return 1;
    }
    if (c == 0xca) {
        if (r->end - r->p < 4) return 0;
        uint32_t u = (uint32_t)be(r->p, 4);
        float f;
        memcpy(&f, &u, 4);
        *v = f; /* exact */
        r->p += 4;
        return 1;
    }
    return 0;
}

/* 1 and a bin (8/16/32) of little-endian float32 ranges, all finite and >= 0, else 0. */
static int read_ranges(reader_t *r, const uint8_t **s, Py_ssize_t *n) {
    if (r->p >= r->end) return 0;
    uint8_t c = *r->p++;
    int width = c == 0xc4 ? 1 : c == 0xc5 ? 2 : c == 0xc6 ? 4 : 0;
    if (!width || r->end - r->p < width) return 0;
    *n = (Py_ssize_t)be(r->p, width);
    r->p += width;
    if (r->end - r->p < *n || *n % 4 || *n > 4 * MAX_BEAMS) return 0;
    *s = r->p;
    r->p += *n;
    for (Py_ssize_t i = 0; i < *n; i += 4) {
        uint32_t bits = (uint32_t)(*s)[i] | (uint32_t)(*s)[i + 1] << 8 |
                        (uint32_t)(*s)[i + 2] << 16 | (uint32_t)(*s)[i + 3] << 24;
        /* Below +inf's bits: the finite non-negative floats; 0x80000000 is -0.0, which
         * the Python decoder lets through (-0.0 >= 0). Anything else: negative, inf, NaN. */
        if (bits >= 0x7F800000u && bits != 0x80000000u) return 0;
    }
    return 1;
}

static int same(const uint8_t *s, Py_ssize_t n, const char *lit) {
    return (size_t)n == strlen(lit) && memcmp(s, lit, (size_t)n) == 0;
}

/* The message, or None to leave `data` to the Python decoder. */
static PyObject *decode_one(message_t *m, const uint8_t *buf, Py_ssize_t len) {
    if (m->cls == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "_wire_kernel.bind was not called");
        return NULL;
    }
    if (len > MAX_PAYLOAD_BYTES) Py_RETURN_NONE;
    reader_t r = {buf, buf + len};
    Py_ssize_t entries;
    if (r.p < r.end && (*r.p & 0xf0) == 0x80) {
        entries = *r.p++ & 0x0f;
    } else if (r.end - r.p >= 3 && *r.p == 0xde) {
        entries = (Py_ssize_t)be(r.p + 1, 2);
        r.p += 3;
    } else {
        Py_RETURN_NONE;
    }
    if (entries != m->n_fields + 2) Py_RETURN_NONE; /* the fields, "v" and "type" */
    PyObject *values[MAX_FIELDS] = {NULL};
    int seen_v = 0, seen_type = 0;
    PyObject *result = NULL; /* NULL with an exception set, None, or the message */
    for (Py_ssize_t e = 0; e < entries; e++) {
        const uint8_t *key;
        Py_ssize_t key_n;
        if (r.p >= r.end || (*r.p & 0xe0) != 0xa0 || !read_str(&r, &key, &key_n)) goto decline;
        if (same(key, key_n, "v")) {
            int64_t v;
            if (seen_v++ || !read_int(&r, &v) || v != 1) goto decline;
            continue;
        }
        if (same(key, key_n, "type")) {
            const uint8_t *s;
            Py_ssize_t n;
            if (seen_type++ || !read_str(&r, &s, &n) || !same(s, n, m->type_name)) goto decline;
            continue;
        }
        int i = 0;
        while (i < m->n_fields && !same(key, key_n, m->fields[i].key)) i++;
        if (i == m->n_fields || values[i] != NULL) goto decline; /* unknown, or twice */
        const field_t *f = &m->fields[i];
        switch (f->kind) {
            case F_INT: {
                int64_t v;
                if (!read_int(&r, &v) || v < f->lo || v > f->hi) goto decline;
                values[i] = PyLong_FromLongLong(v);
                break;
            }
            case F_REAL: {
                double v;
                if (!read_real(&r, &v) || !isfinite(v) || v < f->real_lo) goto decline;
                values[i] = PyFloat_FromDouble(v);
                break;
            }
            case F_ROLE: {
                const uint8_t *s;
                Py_ssize_t n;
                if (!read_str(&r, &s, &n)) goto decline;
                PyObject *role = same(s, n, "leader") ? roles[0]
                                 : same(s, n, "follower") ? roles[1]
                                                          : NULL;
                if (role == NULL) goto decline;
                Py_INCREF(role);
                values[i] = role;
                break;
            }
            case F_RANGES: {
                const uint8_t *s;
                Py_ssize_t n;
                if (!read_ranges(&r, &s, &n)) goto decline;
                PyObject *raw = PyBytes_FromStringAndSize((const char *)s, n);
                if (raw == NULL) goto done; /* an exception is set */
                values[i] = PyObject_CallOneArg(ranges_from, raw);
                Py_DECREF(raw);
                break;
            }
        }
        if (values[i] == NULL) goto done; /* an exception is set */
    }
    if (r.p != r.end || !seen_v || !seen_type) goto decline;
    /* What a frozen dataclass's __init__ does: object.__new__, then object.__setattr__. */
    PyTypeObject *cls = (PyTypeObject *)m->cls;
    result = cls->tp_new(cls, empty_tuple, NULL);
    if (result == NULL) goto done; /* an exception is set */
    for (int i = 0; i < m->n_fields; i++) {
        if (PyObject_GenericSetAttr(result, m->attrs[i], values[i]) < 0) {
            Py_CLEAR(result);
            goto done; /* an exception is set */
        }
    }
    goto done;
decline:
    result = Py_None;
    Py_INCREF(result);
done:
    for (int i = 0; i < m->n_fields; i++) Py_XDECREF(values[i]);
    return result;
}

static PyObject *decode(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2 || !PyLong_Check(args[0]) || !PyBytes_Check(args[1])) {
        PyErr_SetString(PyExc_TypeError, "decode(which: int, data: bytes)");
        return NULL;
    }
    long which = PyLong_AsLong(args[0]);
    if (which < 0 || which > 2) {
        PyErr_SetString(PyExc_ValueError, "decode: which is 0 (pose), 1 (cmd) or 2 (sensors)");
        return NULL;
    }
    return decode_one(&messages[which], (const uint8_t *)PyBytes_AS_STRING(args[1]),
                      PyBytes_GET_SIZE(args[1]));
}

/* -- encoding ------------------------------------------------------------------------------ */

typedef struct {
    char *buf;
    Py_ssize_t len, cap;
} writer_t;

static int grow(writer_t *w, Py_ssize_t more) {
    if (w->len + more <= w->cap) return 1;
    Py_ssize_t cap = (w->len + more) * 2;
    char *buf = PyMem_Realloc(w->buf, cap);
    if (buf == NULL) {
        PyErr_NoMemory();
        return 0;
    }
    w->buf = buf;
    w->cap = cap;
    return 1;
}

static int put(writer_t *w, const void *p, Py_ssize_t n) {
    if (!grow(w, n)) return 0;
    memcpy(w->buf + w->len, p, n);
    w->len += n;
    return 1;
}

static int put_be(writer_t *w, uint8_t code, uint64_t v, int width) {
    uint8_t b[9] = {code};
    for (int i = 0; i < width; i++) b[1 + i] = (uint8_t)(v >> (8 * (width - 1 - i)));
    return put(w, b, 1 + width);
}

/* An int as msgpack-python packs it: the smallest of its formats, unsigned ones for >= 0. */
static int put_int(writer_t *w, int64_t d) {
    if (d < -(1LL << 5)) {
        if (d < -(1LL << 15)) {
            if (d < -(1LL << 31)) return put_be(w, 0xd3, (uint64_t)d, 8);
            return put_be(w, 0xd2, (uint64_t)(uint32_t)(int32_t)d, 4);
        }
        if (d < -(1LL << 7)) return put_be(w, 0xd1, (uint64_t)(uint16_t)(int16_t)d, 2);
        return put_be(w, 0xd0, (uint64_t)(uint8_t)(int8_t)d, 1);
    }
    if (d < (1LL << 7)) {
        uint8_t b = (uint8_t)(int8_t)d; /* positive or negative fixint */
        return put(w, &b, 1);
    }
    if (d < (1LL << 16)) {
        if (d < (1LL << 8)) return put_be(w, 0xcc, (uint64_t)d, 1);
        return put_be(w, 0xcd, (uint64_t)d, 2);
    }
    if (d < (1LL << 32)) return put_be(w, 0xce, (uint64_t)d, 4);
    return put_be(w, 0xcf, (uint64_t)d, 8);
}

static int put_str(writer_t *w, const char *s, Py_ssize_t n) {
    int ok;
    if (n < 32) {
        uint8_t b = (uint8_t)(0xa0 | n);
        ok = put(w, &b, 1);
    } else if (n < 256) {
        ok = put_be(w, 0xd9, (uint64_t)n, 1);
    } else if (n < 65536) {
        ok = put_be(w, 0xda, (uint64_t)n, 2);
    } else {
        ok = put_be(w, 0xdb, (uint64_t)n, 4);
    }
    return ok && put(w, s, n);
}

static int put_bin(writer_t *w, const void *s, Py_ssize_t n) {
    int ok = n < 256 ? put_be(w, 0xc4, (uint64_t)n, 1)
             : n < 65536 ? put_be(w, 0xc5, (uint64_t)n, 2)
                         : put_be(w, 0xc6, (uint64_t)n, 4);
    return ok && put(w, s, n);
}

/* 1 if `v` was written, 0 to decline (the Python encoder decides), -1 on an error. */
static int put_value(writer_t *w, const field_t *f, PyObject *v) {
    switch (f->kind) {
        case F_INT: {
            if (!PyLong_Check(v)) return 0; /* a numpy int, a float...: int() of it in Python */
            int overflow;
            long long d = PyLong_AsLongLongAndOverflow(v, &overflow);
            if (overflow || (d == -1 && PyErr_Occurred())) {
                PyErr_Clear();
                return 0;
            }
            return put_int(w, d) ? 1 : -1;
        }
        case F_REAL: {
            if (!PyFloat_Check(v)) return 0;
            double d = PyFloat_AS_DOUBLE(v);
            uint64_t u;
            memcpy(&u, &d, 8);
            return put_be(w, 0xcb, u, 8) ? 1 : -1;
        }
        case F_ROLE: {
            if (!PyUnicode_CheckExact(v)) return 0;
            Py_ssize_t n;
            const char *s = PyUnicode_AsUTF8AndSize(v, &n);
            if (s == NULL) {
                PyErr_Clear();
                return 0;
            }
            return put_str(w, s, n) ? 1 : -1;
        }
        case F_RANGES: {
            Py_buffer b;
            if (PyObject_GetBuffer(v, &b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
                PyErr_Clear();
                return 0;
            }
            int little = 1;
            little = *(char *)&little;
            int ok = b.ndim == 1 && b.itemsize == 4 && b.format != NULL &&
                     (strcmp(b.format, "<f") == 0 || (little && strcmp(b.format, "f") == 0));
            int r = ok ? (put_bin(w, b.buf, b.len) ? 1 : -1) : 0;
            PyBuffer_Release(&b);
            return r;
        }
    }
    return 0;
}

static PyObject *encode(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2 || !PyLong_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "encode(which: int, msg)");
        return NULL;
    }
    long which = PyLong_AsLong(args[0]);
    if (which < 0 || which > 2) {
        PyErr_SetString(PyExc_ValueError, "encode: which is 0 (pose), 1 (cmd) or 2 (sensors)");
        return NULL;
    }
    message_t *m = &messages[which];
    if (m->cls == NULL || Py_TYPE(args[1]) != (PyTypeObject *)m->cls) {
        PyErr_SetString(PyExc_TypeError, "encode: not the bound message class");
        return NULL;
    }
    writer_t w = {NULL, 0, 0};
    PyObject *result = NULL;
    uint8_t head = (uint8_t)(0x80 | (m->n_fields + 2)); /* the fields, "v" and "type" */
    if (!put(&w, &head, 1)) goto done;
    for (int i = 0; i < m->n_fields; i++) {
        const field_t *f = &m->fields[i];
        PyObject *v = PyObject_GetAttr(args[1], m->attrs[i]);
        if (v == NULL) goto done;
        int r = put_str(&w, f->key, (Py_ssize_t)strlen(f->key)) ? put_value(&w, f, v) : -1;
        Py_DECREF(v);
        if (r < 0) goto done;
        if (r == 0) {
            result = Py_None;
            Py_INCREF(result);
            goto done;
        }
    }
    if (!put_str(&w, "v", 1) || !put_int(&w, 1) || !put_str(&w, "type", 4) ||
        !put_str(&w, m->type_name, (Py_ssize_t)strlen(m->type_name)))
        goto done;
    result = PyBytes_FromStringAndSize(w.buf, w.len);
done:
    PyMem_Free(w.buf);
    return result;
}

static PyObject *bind(PyObject *self, PyObject *args) {
    PyObject *pose, *cmd, *sensors, *from;
    if (!PyArg_ParseTuple(args, "O!O!O!O", &PyType_Type, &pose, &PyType_Type, &cmd,
                          &PyType_Type, &sensors, &from))
        return NULL;
    PyObject *classes[3] = {pose, cmd, sensors};
    for (int k = 0; k < 3; k++) {
        Py_INCREF(classes[k]);
        Py_XSETREF(messages[k].cls, classes[k]);
    }
    Py_INCREF(from);
    Py_XSETREF(ranges_from, from);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"decode", (PyCFunction)(void (*)(void))decode, METH_FASTCALL,
     "decode(which, data): the PoseMsg (0), CmdMsg (1) or SensorsMsg (2) in `data`, or None "
     "where the Python decoder must decide."},
    {"encode", (PyCFunction)(void (*)(void))encode, METH_FASTCALL,
     "encode(which, msg): the msgpack bytes `swarm.messages.encode` writes for a PoseMsg (0), "
     "CmdMsg (1) or SensorsMsg (2), or None where it must (a field of another type)."},
    {"bind", bind, METH_VARARGS,
     "bind(PoseMsg, CmdMsg, SensorsMsg, ranges_from): the classes to build, and the callable "
     "that makes a scan's array from its bytes."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "_wire_kernel",
    .m_doc = "Compiled codec of the per-tick messages (swarm.messages).",
    .m_size = -1,
    .m_methods = methods,
};

PyMODINIT_FUNC PyInit__wire_kernel(void) {
    empty_tuple = PyTuple_New(0);
    roles[0] = PyUnicode_InternFromString("leader");
    roles[1] = PyUnicode_InternFromString("follower");
    if (empty_tuple == NULL || roles[0] == NULL || roles[1] == NULL) return NULL;
    for (int k = 0; k < 3; k++)
        for (int i = 0; i < messages[k].n_fields; i++) {
            messages[k].attrs[i] = PyUnicode_InternFromString(messages[k].fields[i].attr);
            if (messages[k].attrs[i] == NULL) return NULL;
        }
    return PyModule_Create(&module);
}
