/* What the compiled kernels (setup.py) share: checking a buffer's size before reading it, and
 * releasing the buffers PyArg_ParseTuple took. */
#ifndef SWARM_KERNEL_BUFFERS_H
#define SWARM_KERNEL_BUFFERS_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

/* 1 if `buf` holds n items of `item` bytes; else 0 with a ValueError naming the argument. */
static inline int sized(const Py_buffer *buf, Py_ssize_t n, Py_ssize_t item, const char *name) {
    if (buf->len != n * item) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd bytes, got %zd", name, n * item,
                     buf->len);
        return 0;
    }
    return 1;
}

/* Release each of the n buffers that was taken (a zeroed Py_buffer was not). */
static inline void release_all(Py_buffer *b, int n) {
    for (int i = 0; i < n; i++)
        if (b[i].obj != NULL) PyBuffer_Release(&b[i]);
}

#endif
