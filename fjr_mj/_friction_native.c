/* Optional native Feeny-Moon passive callback for fjr_mj.friction (see that module).
 *
 * A small fixed table keyed by the mjModel pointer holds, per registered model, the motor dof
 * addresses and (fc, mu_k, alpha, beta) of each dof. fjr_passive(m, d) adds -f2(qvel[dof]) to
 * qfrc_passive[dof] for a registered m (any mjData of it) and does nothing for unknown models.
 * Only struct fields are read (m->nv, d->qvel, d->qfrc_passive): no libmujoco symbol is used.
 * The arithmetic is the Python hook's, in the same order:
 *   e = exp(-|b v|);  f2 = fc (mk + ((1 - mk) 2) e / (1 + e e)) tanh(a v);  qfrc -= f2.
 * Build with floating-point contraction off (no FMA) so the bits match Python's.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <mujoco/mjdata.h>
#include <mujoco/mjmodel.h>
#include <mujoco/mujoco.h> /* mjVERSION_HEADER: the layout compiled against */

#define FJR_MJ_HEADER_VERSION mjVERSION_HEADER

#define FJR_MAX_MODELS 64
#define FJR_MAX_DOFS 32

typedef struct {
  const mjModel* model; /* NULL: free slot */
  int n;
  int dof[FJR_MAX_DOFS];
  double fc[FJR_MAX_DOFS], mk[FJR_MAX_DOFS], a[FJR_MAX_DOFS], b[FJR_MAX_DOFS];
  double two_one_minus[FJR_MAX_DOFS]; /* (1 - mk) * 2, exact */
} fjr_entry;

static fjr_entry fjr_table[FJR_MAX_MODELS];

static void fjr_passive(const mjModel* m, mjData* d) {
  for (int i = 0; i < FJR_MAX_MODELS; i++) {
    const fjr_entry* e = &fjr_table[i];
    if (e->model != m) continue;
    const int nv = m->nv;
    for (int k = 0; k < e->n; k++) {
      const int dof = e->dof[k];
      if (dof < 0 || dof >= nv) continue;
      const double v = d->qvel[dof];
      const double x = exp(-fabs(e->b[k] * v));
      const double f2 = e->fc[k] * (e->mk[k] + e->two_one_minus[k] * x / (1.0 + x * x)) *
                        tanh(e->a[k] * v);
      d->qfrc_passive[dof] = d->qfrc_passive[dof] - f2;
    }
    return;
  }
}

static int fjr_find(const mjModel* m) {
  for (int i = 0; i < FJR_MAX_MODELS; i++)
    if (fjr_table[i].model == m) return i;
  return -1;
}

/* register(model_address, rows) -> bool; rows: sequence of (dof, fc, mu_k, alpha, beta).
 * Replaces the model's entry if there is one. False when the table is full or there are too
 * many dofs (the caller then uses the Python hook). */
static PyObject* fjr_register(PyObject* self, PyObject* args) {
  unsigned long long addr;
  PyObject* rows;
  if (!PyArg_ParseTuple(args, "KO", &addr, &rows)) return NULL;
  if (addr == 0) {
    PyErr_SetString(PyExc_ValueError, "null model address");
    return NULL;
  }
  PyObject* seq = PySequence_Fast(rows, "rows must be a sequence");
  if (!seq) return NULL;
  Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
  if (n > FJR_MAX_DOFS) {
    Py_DECREF(seq);
    Py_RETURN_FALSE;
  }
  fjr_entry tmp;
  memset(&tmp, 0, sizeof tmp);
  tmp.n = (int)n;
  for (Py_ssize_t k = 0; k < n; k++) {
    int dof;
    double fc, mk, a, b;
    if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(seq, k), "idddd", &dof, &fc, &mk, &a, &b)) {
      Py_DECREF(seq);
      return NULL;
    }
    tmp.dof[k] = dof;
    tmp.fc[k] = fc;
    tmp.mk[k] = mk;
    tmp.a[k] = a;
    tmp.b[k] = b;
    tmp.two_one_minus[k] = (1.0 - mk) * 2.0;
  }
  Py_DECREF(seq);
  const mjModel* m = (const mjModel*)(uintptr_t)addr;
  int i = fjr_find(m);
  if (i < 0) i = fjr_find(NULL);
  if (i < 0) Py_RETURN_FALSE;
  /* fill the slot before publishing the key (the callback matches on model) */
  fjr_table[i].model = NULL;
  tmp.model = NULL;
  fjr_table[i] = tmp;
  fjr_table[i].model = m;
  Py_RETURN_TRUE;
}

/* unregister(model_address) -> bool: whether the model had an entry. */
static PyObject* fjr_unregister(PyObject* self, PyObject* args) {
  unsigned long long addr;
  if (!PyArg_ParseTuple(args, "K", &addr)) return NULL;
  int i = fjr_find((const mjModel*)(uintptr_t)addr);
  if (i < 0 || addr == 0) Py_RETURN_FALSE;
  fjr_table[i].model = NULL;
  fjr_table[i].n = 0;
  Py_RETURN_TRUE;
}

/* clear(): drop every entry. */
static PyObject* fjr_clear(PyObject* self, PyObject* noargs) {
  for (int i = 0; i < FJR_MAX_MODELS; i++) {
    fjr_table[i].model = NULL;
    fjr_table[i].n = 0;
  }
  Py_RETURN_NONE;
}

/* registered() -> int: number of models in the table. */
static PyObject* fjr_registered(PyObject* self, PyObject* noargs) {
  long c = 0;
  for (int i = 0; i < FJR_MAX_MODELS; i++)
    if (fjr_table[i].model != NULL) c++;
  return PyLong_FromLong(c);
}

static PyMethodDef fjr_methods[] = {
    {"register", fjr_register, METH_VARARGS,
     "register(model_address, rows) -> bool; rows: (dof, fc, mu_k, alpha, beta) per dof"},
    {"unregister", fjr_unregister, METH_VARARGS, "unregister(model_address) -> bool"},
    {"clear", fjr_clear, METH_NOARGS, "clear(): drop every entry"},
    {"registered", fjr_registered, METH_NOARGS, "registered() -> number of models in the table"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef fjr_module = {PyModuleDef_HEAD_INIT, "_friction_native",
                                        "Native Feeny-Moon mjcb_passive for fjr_mj.friction", -1,
                                        fjr_methods};

PyMODINIT_FUNC PyInit__friction_native(void) {
  PyObject* mod = PyModule_Create(&fjr_module);
  if (!mod) return NULL;
  if (PyModule_AddObject(mod, "callback_address",
                         PyLong_FromUnsignedLongLong((unsigned long long)(uintptr_t)&fjr_passive)) <
      0) {
    Py_DECREF(mod);
    return NULL;
  }
  PyModule_AddIntConstant(mod, "MAX_MODELS", FJR_MAX_MODELS);
  PyModule_AddIntConstant(mod, "MAX_DOFS", FJR_MAX_DOFS);
  /* The mjData layout this was compiled against; fjr_mj.friction uses the hook only when the
     running MuJoCo reports the same version (mj_version()), else the struct offsets of
     d->qvel / d->qfrc_passive could differ. */
  PyModule_AddIntConstant(mod, "HEADER_VERSION", FJR_MJ_HEADER_VERSION);
  return mod;
}
