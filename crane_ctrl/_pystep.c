/* _pystep: the Python entry of the C control step without ctypes (issue #22 item 4).
 *
 * CHinfController's hot call copies its four input vectors into the bound input
 * buffer and calls crane_hinf_step_block on the bound argument block. Through
 * ctypes that costs one NumPy concatenation and one foreign call (~3 us on the
 * 2-core VM of docs/speed.md); here it is one C function that reads the four
 * arrays through the buffer protocol, copies them and calls the step through the
 * library's own function pointer (taken from the ctypes-loaded library, so this
 * module links nothing and the step is the very same code).
 *
 *   bind(step_fn, block, inputs) -> capsule   (three addresses, from ctypes)
 *   step(capsule, x_hat, u_prev, x_d, u_ff) -> int status, or None
 *
 * step returns None without calling the library when an input is not a
 * C-contiguous float64 buffer of length 6, 2, 6, 2 (the caller then takes its
 * checking path, which names the bad input). The GIL is released around the
 * C step, as ctypes does. Built on first use by crane_ctrl.cbuild.build_extension.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

typedef int (*step_fn)(void *block);

typedef struct {
    step_fn fn;
    void *block;
    double *inputs; /* x_hat(6) u_prev(2) x_d(6) u_ff(2) */
} binding;

static const char CAPSULE[] = "crane_ctrl._pystep.binding";

static void free_binding(PyObject *capsule)
{
    PyMem_Free(PyCapsule_GetPointer(capsule, CAPSULE));
}

static PyObject *bind(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "bind(step_fn, block, inputs): 3 addresses");
        return NULL;
    }
    binding *b = PyMem_Malloc(sizeof *b);
    if (b == NULL)
        return PyErr_NoMemory();
    void *fn = PyLong_AsVoidPtr(args[0]);
    b->block = PyLong_AsVoidPtr(args[1]);
    b->inputs = PyLong_AsVoidPtr(args[2]);
    if (PyErr_Occurred() || fn == NULL || b->block == NULL || b->inputs == NULL) {
        PyMem_Free(b);
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "bind: a null address");
        return NULL;
    }
    /* an object pointer to a function pointer: the address ctypes gave */
    memcpy(&b->fn, &fn, sizeof b->fn);
    PyObject *capsule = PyCapsule_New(b, CAPSULE, free_binding);
    if (capsule == NULL)
        PyMem_Free(b);
    return capsule;
}

/* copy one float64 vector of length n into dst; 0 if obj is not one */
static int copy_vector(PyObject *obj, double *dst, Py_ssize_t n)
{
    Py_buffer view;
    if (PyObject_GetBuffer(obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) != 0) {
        PyErr_Clear();
        return 0;
    }
    const char *f = view.format;
    int ok = view.itemsize == (Py_ssize_t)sizeof(double) && view.len == n * view.itemsize
             && f != NULL && (strcmp(f, "d") == 0 || strcmp(f, "<d") == 0 || strcmp(f, "=d") == 0);
    if (ok)
        memcpy(dst, view.buf, (size_t)view.len);
    PyBuffer_Release(&view);
    return ok;
}

static PyObject *step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "step(binding, x_hat, u_prev, x_d, u_ff)");
        return NULL;
    }
    binding *b = PyCapsule_GetPointer(args[0], CAPSULE);
    if (b == NULL)
        return NULL;
    double *in = b->inputs;
    if (!copy_vector(args[1], in, 6) || !copy_vector(args[2], in + 6, 2)
        || !copy_vector(args[3], in + 8, 6) || !copy_vector(args[4], in + 14, 2))
        Py_RETURN_NONE;
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = b->fn(b->block);
    Py_END_ALLOW_THREADS
    return PyLong_FromLong(status);
}

static PyMethodDef methods[] = {
    {"bind", (PyCFunction)(void (*)(void))bind, METH_FASTCALL,
     "bind(step_fn, block, inputs) -> binding: the step's function, argument block and "
     "input buffer (addresses)"},
    {"step", (PyCFunction)(void (*)(void))step, METH_FASTCALL,
     "step(binding, x_hat, u_prev, x_d, u_ff) -> status, or None for inputs that are "
     "not contiguous float64 vectors of lengths 6, 2, 6, 2"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_pystep",
    "The C control step's Python entry without ctypes (crane_ctrl.cbackend).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__pystep(void)
{
    return PyModule_Create(&module);
}
