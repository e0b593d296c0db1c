/* fjr.feeny_moon: Feeny-Moon motor-side friction as a MuJoCo passive engine plugin.
 *
 *   f2(v) = fc (mu_k + (1 - mu_k) sech(beta v)) tanh(alpha v),   qfrc_passive[dof] -= f2(qvel[dof])
 *
 * One instance per motor joint, declared in the MJCF:
 *
 *   <extension>
 *     <plugin plugin="fjr.feeny_moon">
 *       <instance name="friction1">
 *         <config key="joint" value="motor1"/>
 *         <config key="coulomb" value="0.1"/>   fc, N m            (>= 0)
 *         <config key="mu_k" value="0.5"/>      kinetic/static     (in [0, 1])
 *         <config key="alpha" value="50"/>      tanh steepness, s/rad (>= 0)
 *         <config key="beta" value="5"/>        Stribeck decay, s/rad (>= 0)
 *       </instance>
 *     </plugin>
 *   </extension>
 *
 * The instance acts on the single degree of freedom of the named hinge or slide joint. It keeps
 * no state (nstate = 0): the parsed configuration lives in plugin_data, together with the model
 * and the configuration text it was parsed from. A Batch that runs other models on the same
 * mjData (set_models), or per-simulation model fields on one model (expand, plugin_attr
 * included), hands the compute callback another model or another text; the configuration is
 * then parsed again, so the friction always follows the model being stepped.
 *
 * Arithmetic, in the order of fjr_mj.friction.feeny_moon (the numpy oracle; built without
 * floating-point contraction so that no FMA changes the roundings):
 *   x = exp(-|beta v|);  sech = 2 x / (1 + x x);  f2 = fc (mu_k + (1 - mu_k) sech) tanh(alpha v)
 * libm's exp and tanh may differ from numpy's by an ulp, so the two agree to rounding.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mjplugin.h>
#include <mujoco/mujoco.h>

#define FJR_PLUGIN_NAME "fjr.feeny_moon"

static const char* fjr_attributes[] = {"joint", "coulomb", "mu_k", "alpha", "beta"};
enum { FJR_NATTR = sizeof(fjr_attributes) / sizeof(fjr_attributes[0]) };

#define FJR_ATTR_CACHE 512

typedef struct {
  const mjModel* model; /* the model the fields below were parsed from */
  int attr_len;         /* its configuration text (plugin_attr of the instance), for */
  char attr[FJR_ATTR_CACHE]; /* telling a change of configuration under the same model */
  int dof;
  double fc, mk, a, b;
  double one_minus; /* 1 - mk */
} fjr_friction;

/* The MuJoCo version these headers describe (the plugin's mjModel/mjData layout). */
int fjr_feeny_moon_header_version(void) { return mjVERSION_HEADER; }

static int fjr_number(const mjModel* m, int instance, const char* key, double lo, double hi,
                      double* out) {
  const char* s = mj_getPluginConfig(m, instance, key);
  if (s == NULL || s[0] == '\0') {
    mju_warning("%s: instance %d: config '%s' is missing (expected a number)", FJR_PLUGIN_NAME,
                instance, key);
    return -1;
  }
  char* end = NULL;
  double v = strtod(s, &end);
  while (end && (*end == ' ' || *end == '\t')) end++;
  if (end == s || (end && *end != '\0') || !isfinite(v) || v < lo || v > hi) {
    mju_warning("%s: instance %d: config '%s' = '%s': expected a finite number in [%g, %g]",
                FJR_PLUGIN_NAME, instance, key, s, lo, hi);
    return -1;
  }
  *out = v;
  return 0;
}

/* The instance's configuration text in m->plugin_attr and its length in bytes. */
static const char* fjr_attr(const mjModel* m, int instance, int* len) {
  int start = m->plugin_attradr[instance];
  int end = instance + 1 < m->nplugin ? m->plugin_attradr[instance + 1] : (int)m->npluginattr;
  *len = end - start;
  return m->plugin_attr + start;
}

/* Parse the instance's configuration from model m into f; 0 on success, -1 on failure. */
static int fjr_parse(const mjModel* m, int instance, fjr_friction* f) {
  const char* jname = mj_getPluginConfig(m, instance, "joint");
  if (jname == NULL || jname[0] == '\0') {
    mju_warning("%s: instance %d: config 'joint' is missing (expected a joint name)",
                FJR_PLUGIN_NAME, instance);
    return -1;
  }
  int jnt = mj_name2id(m, mjOBJ_JOINT, jname);
  if (jnt < 0) {
    mju_warning("%s: instance %d: config 'joint' = '%s': no joint of that name", FJR_PLUGIN_NAME,
                instance, jname);
    return -1;
  }
  if (m->jnt_type[jnt] != mjJNT_HINGE && m->jnt_type[jnt] != mjJNT_SLIDE) {
    mju_warning("%s: instance %d: joint '%s' is not a hinge or slide joint", FJR_PLUGIN_NAME,
                instance, jname);
    return -1;
  }
  double fc, mk, a, b;
  if (fjr_number(m, instance, "coulomb", 0.0, INFINITY, &fc) ||
      fjr_number(m, instance, "mu_k", 0.0, 1.0, &mk) ||
      fjr_number(m, instance, "alpha", 0.0, INFINITY, &a) ||
      fjr_number(m, instance, "beta", 0.0, INFINITY, &b)) {
    return -1;
  }
  f->dof = m->jnt_dofadr[jnt];
  f->fc = fc;
  f->mk = mk;
  f->a = a;
  f->b = b;
  f->one_minus = 1.0 - mk;
  f->model = m;
  const char* attr = fjr_attr(m, instance, &f->attr_len);
  if (f->attr_len <= FJR_ATTR_CACHE) memcpy(f->attr, attr, (size_t)f->attr_len);
  return 0;
}

/* Whether f was parsed from this model's current configuration of the instance. A batch may
 * step simulations with per-simulation model fields (plugin_attr included) on one mjModel, so
 * the pointer alone does not tell; the configuration text is compared as well (~100 bytes). */
static int fjr_current(const mjModel* m, int instance, const fjr_friction* f) {
  if (f->model != m) return 0;
  int len;
  const char* attr = fjr_attr(m, instance, &len);
  return len == f->attr_len && len <= FJR_ATTR_CACHE && memcmp(attr, f->attr, (size_t)len) == 0;
}

static int fjr_nstate(const mjModel* m, int instance) { return 0; }

static int fjr_init(const mjModel* m, mjData* d, int instance) {
  fjr_friction* f = (fjr_friction*)calloc(1, sizeof(fjr_friction));
  if (f == NULL) return -1;
  if (fjr_parse(m, instance, f) != 0) {
    free(f);
    return -1;
  }
  d->plugin_data[instance] = (uintptr_t)f;
  return 0;
}

static void fjr_destroy(mjData* d, int instance) {
  free((void*)d->plugin_data[instance]);
  d->plugin_data[instance] = 0;
}

static void fjr_copy(mjData* dest, const mjModel* m, const mjData* src, int instance) {
  fjr_friction* f = (fjr_friction*)calloc(1, sizeof(fjr_friction));
  if (f == NULL) {
    mju_error("%s: out of memory copying mjData", FJR_PLUGIN_NAME);
    return;
  }
  const fjr_friction* s = (const fjr_friction*)src->plugin_data[instance];
  if (s != NULL) *f = *s;
  else if (fjr_parse(m, instance, f) != 0) {
    free(f);
    mju_error("%s: instance %d: bad configuration", FJR_PLUGIN_NAME, instance);
    return;
  }
  dest->plugin_data[instance] = (uintptr_t)f;
}

static void fjr_reset(const mjModel* m, mjtNum* plugin_state, void* plugin_data, int instance) {}

static void fjr_compute(const mjModel* m, mjData* d, int instance, int capability_bit) {
  if (!(capability_bit & mjPLUGIN_PASSIVE)) return;
  fjr_friction* f = (fjr_friction*)d->plugin_data[instance];
  if (f == NULL) return;
  if (!fjr_current(m, instance, f) && fjr_parse(m, instance, f) != 0) {
    mju_error("%s: instance %d: bad configuration in the model being stepped", FJR_PLUGIN_NAME,
              instance);
    return;
  }
  const int dof = f->dof;
  const double v = d->qvel[dof];
  const double x = exp(-fabs(f->b * v));
  const double sech = 2.0 * x / (1.0 + x * x);
  const double f2 = f->fc * (f->mk + f->one_minus * sech) * tanh(f->a * v);
  d->qfrc_passive[dof] = d->qfrc_passive[dof] - f2;
}

mjPLUGIN_LIB_INIT(fjr_feeny_moon) {
  /* registering twice (the library loaded again under another path) is a no-op */
  if (mjp_getPlugin(FJR_PLUGIN_NAME, NULL) != NULL) return;
  mjpPlugin plugin;
  mjp_defaultPlugin(&plugin);
  plugin.name = FJR_PLUGIN_NAME;
  plugin.capabilityflags |= mjPLUGIN_PASSIVE;
  plugin.nattribute = FJR_NATTR;
  plugin.attributes = fjr_attributes;
  plugin.nstate = fjr_nstate;
  plugin.init = fjr_init;
  plugin.destroy = fjr_destroy;
  plugin.copy = fjr_copy;
  plugin.reset = fjr_reset;
  plugin.compute = fjr_compute;
  mjp_registerPlugin(&plugin);
}
