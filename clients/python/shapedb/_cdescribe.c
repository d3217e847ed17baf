/*
 * shapedb._cdescribe -- the C client's shapedb_describe (clients/c/src) as a
 * CPython extension: the compiled path of shapedb.geometry.describe.
 *
 * describe(vertices, faces, kind, grid, occupancy) takes C-contiguous
 * (n, 3) float64 and (m, 3) int64 buffers and the options by their wire
 * names, and returns the descriptor's fields as plain objects; arrays are
 * bytearrays (native doubles; the occupancy bits as packed), which
 * shapedb/geometry/descriptor.py views with numpy (no numpy C API here, so
 * the build needs no numpy headers). A failure raises
 * shapedb._cdescribe.Error(status, name, message): the shapedb_status code,
 * its name (the SDK's error code, shapedb_status_name) and the message.
 *
 * The GIL is released during the computation. One context (its workspace
 * kept between calls, at most 64 MiB, see shapedb.h) is cached: a call takes
 * it under the GIL, or makes its own when another thread holds it.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <string.h>

#include "shapedb.h"

static PyObject *CDescribeError;
static shapedb_ctx *cached_ctx; /* guarded by the GIL */

static PyObject *doubles(const double *x, size_t n)
{
    return PyByteArray_FromStringAndSize((const char *)x, (Py_ssize_t)(n * sizeof(double)));
}

/* A (rows, 3) buffer of the given item size and kind ('f' float, 'i' signed
 * integer); rows on success, -1 with ValueError otherwise. */
static Py_ssize_t check_buffer(const Py_buffer *b, const char *name, Py_ssize_t itemsize, char kind)
{
    const char *fmt = b->format ? b->format : "B";
    char code;
    if (*fmt == '<' || *fmt == '=' || *fmt == '@')
        fmt++;
    code = *fmt;
    int ok_kind = kind == 'f' ? code == 'd' : (code == 'q' || code == 'l' || code == 'n');
    if (b->ndim != 2 || b->shape[1] != 3 || b->itemsize != itemsize || !ok_kind || fmt[1] != '\0') {
        PyErr_Format(PyExc_ValueError, "%s must be a C-contiguous (n, 3) %s array", name,
                     kind == 'f' ? "float64" : "int64");
        return -1;
    }
    return b->shape[0];
}

static PyObject *build_result(const shapedb_descriptor *d)
{
    PyObject *frames = PyTuple_New((Py_ssize_t)d->n_frames);
    size_t i;
    if (!frames)
        return NULL;
    for (i = 0; i < d->n_frames; i++) {
        const shapedb_frame *fr = &d->frames[i];
        PyObject *T = doubles(fr->T, 16), *bits, *cent, *item;
        if (fr->bits)
            bits = PyByteArray_FromStringAndSize((const char *)fr->bits, (Py_ssize_t)shapedb_grid_bytes(d->grid));
        else
            bits = Py_NewRef(Py_None);
        if (d->kind == SHAPEDB_IMPROVED_VOXEL)
            cent = fr->n_occupied ? doubles(fr->centroids, 3 * fr->n_occupied) : PyByteArray_FromStringAndSize("", 0);
        else
            cent = Py_NewRef(Py_None);
        item = T && bits && cent ? PyTuple_Pack(3, T, bits, cent) : NULL;
        Py_XDECREF(T);
        Py_XDECREF(bits);
        Py_XDECREF(cent);
        if (!item) {
            Py_DECREF(frames);
            return NULL;
        }
        PyTuple_SET_ITEM(frames, (Py_ssize_t)i, item);
    }
    PyObject *center = doubles(d->center, 3), *moments = doubles(d->moments, 3);
    PyObject *inertia = d->has_inertia ? doubles(d->inertia, 9) : Py_NewRef(Py_None);
    PyObject *genus = d->has_genus ? PyLong_FromLongLong((long long)d->genus) : Py_NewRef(Py_None);
    PyObject *out = NULL;
    if (center && moments && inertia && genus)
        out = Py_BuildValue("(dOdOOOOiiis)", d->volume, center, d->scale, moments, frames, inertia, genus,
                            d->closed, d->hull_fallback, d->inverted, shapedb_degenerate_name((int)d->degenerate));
    Py_XDECREF(center);
    Py_XDECREF(moments);
    Py_XDECREF(inertia);
    Py_XDECREF(genus);
    Py_DECREF(frames);
    return out;
}

static PyObject *py_describe(PyObject *self, PyObject *args)
{
    PyObject *vobj, *fobj, *out = NULL;
    const char *kind_name, *occ_name;
    int kind, grid, occupancy, rc;
    Py_buffer vb, fb;
    Py_ssize_t nv, nf;
    shapedb_options opt;
    shapedb_descriptor *d = NULL;
    shapedb_ctx *ctx;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOsis:describe", &vobj, &fobj, &kind_name, &grid, &occ_name))
        return NULL;
    if ((kind = shapedb_kind_from_name(kind_name)) < 0 || (occupancy = shapedb_occupancy_from_name(occ_name)) < 0) {
        PyErr_Format(PyExc_ValueError, "unknown kind %R or occupancy %R", PyTuple_GET_ITEM(args, 2),
                     PyTuple_GET_ITEM(args, 4));
        return NULL;
    }
    if (PyObject_GetBuffer(vobj, &vb, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return NULL;
    if (PyObject_GetBuffer(fobj, &fb, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&vb);
        return NULL;
    }
    if ((nv = check_buffer(&vb, "vertices", (Py_ssize_t)sizeof(double), 'f')) < 0
        || (nf = check_buffer(&fb, "faces", (Py_ssize_t)sizeof(int64_t), 'i')) < 0)
        goto done;
    opt.kind = (shapedb_kind)kind;
    opt.grid = grid;
    opt.occupancy = (shapedb_occupancy)occupancy;
    ctx = cached_ctx;
    cached_ctx = NULL;
    if (!ctx && !(ctx = shapedb_ctx_new(NULL))) {
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    rc = shapedb_describe(ctx, (const double *)vb.buf, (size_t)nv, (const int64_t *)fb.buf, (size_t)nf, &opt, &d);
    Py_END_ALLOW_THREADS
    if (rc == SHAPEDB_OK)
        out = build_result(d);
    else {
        PyObject *err = Py_BuildValue("(iss)", rc, shapedb_status_name(rc), shapedb_errstr(ctx));
        if (err) {
            PyErr_SetObject(CDescribeError, err); /* does not steal err */
            Py_DECREF(err);
        }
    }
    shapedb_descriptor_free(d);
    if (!cached_ctx)
        cached_ctx = ctx;
    else
        shapedb_ctx_free(ctx);
done:
    PyBuffer_Release(&vb);
    PyBuffer_Release(&fb);
    return out;
}

static PyMethodDef methods[] = {
    {"describe", py_describe, METH_VARARGS,
     "describe(vertices, faces, kind, grid, occupancy) -> (volume, center, scale, moments, frames, inertia, genus,\n"
     "closed, hull_fallback, inverted, degenerate); frames: ((T, bits, centroids), ...).\n"
     "vertices: C-contiguous (n, 3) float64; faces: C-contiguous (m, 3) int64; kind, occupancy: wire names.\n"
     "Arrays are bytearrays of native doubles. Raises Error(status, name, message) on a shapedb_status."},
    {NULL, NULL, 0, NULL}};

static void module_free(void *m)
{
    (void)m;
    shapedb_ctx_free(cached_ctx);
    cached_ctx = NULL;
}

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "shapedb._cdescribe",
                                    "libshapedb's describe (clients/c/src), compiled into the SDK.", -1, methods,
                                    NULL, NULL, NULL, module_free};

PyMODINIT_FUNC PyInit__cdescribe(void)
{
    PyObject *m = PyModule_Create(&module);
    if (!m)
        return NULL;
    CDescribeError = PyErr_NewException("shapedb._cdescribe.Error", PyExc_Exception, NULL);
    if (!CDescribeError || PyModule_AddObjectRef(m, "Error", CDescribeError) < 0
        || PyModule_AddIntConstant(m, "PROTOCOL", SHAPEDB_PROTOCOL) < 0
        || PyModule_AddIntConstant(m, "MAX_FRAMES", SHAPEDB_MAX_FRAMES) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
