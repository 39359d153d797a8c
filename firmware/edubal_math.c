/* edubal_math.c - sine, cosine and arc tangent in portable float arithmetic (edubal_math.h). */
#include "edubal_math.h"

#include <math.h> /* signbit only */
#include <stdint.h>

#define PI_F 3.14159265358979323846f
#define PIO2_F 1.57079632679489661923f
#define PIO4_F 0.78539816339744830962f
#define FOPI_F 1.27323954473516268615f /* 4 / pi */
/* pi/4 = DP1 + DP2 + DP3; DP1 and DP2 have few enough bits that j * DP1 and j * DP2 are
 * exact for j < 2^16 */
#define DP1_F 0.78515625f
#define DP2_F 2.4187564849853515625e-4f
#define DP3_F 3.77489497744594108e-8f

static int is_nan(float x) { return x != x; }

/* the polynomials on [-pi/4, pi/4], z = r * r */
static float sin_poly(float r, float z) {
  return ((-1.9515295891e-4f * z + 8.3321608736e-3f) * z - 1.6666654611e-1f) * z * r + r;
}
static float cos_poly(float z) {
  return ((2.443315711809948e-5f * z - 1.388731625493765e-3f) * z + 4.166664568298827e-2f) *
             z * z - 0.5f * z + 1.0f;
}

/* x = j pi/4 + r with j even (0..7 after the octant is folded), |r| <= pi/4 */
static float reduce(float ax, int32_t *octant) {
  int32_t j = (int32_t)(FOPI_F * ax);
  float y = (float)j;
  if (j & 1) {
    j += 1;
    y += 1.0f;
  }
  *octant = j & 7;
  return ((ax - y * DP1_F) - y * DP2_F) - y * DP3_F;
}

float edubal_sinf(float x) {
  float ax = x < 0.0f ? -x : x, r, z, v;
  int32_t j, negative = x < 0.0f;
  if (is_nan(x) || ax > 3.0e38f) return x - x; /* NaN for NaN and +-inf */
  if (ax > EDUBAL_TRIG_RANGE) return 0.0f;
  r = reduce(ax, &j);
  if (j > 3) {
    negative = !negative;
    j -= 4;
  }
  z = r * r;
  v = (j == 1 || j == 2) ? cos_poly(z) : sin_poly(r, z);
  return negative ? -v : v;
}

float edubal_cosf(float x) {
  float ax = x < 0.0f ? -x : x, r, z, v;
  int32_t j, negative = 0;
  if (is_nan(x) || ax > 3.0e38f) return x - x;
  if (ax > EDUBAL_TRIG_RANGE) return 1.0f;
  r = reduce(ax, &j);
  if (j > 3) {
    negative = 1;
    j -= 4;
  }
  if (j > 1) negative = !negative;
  z = r * r;
  v = (j == 1 || j == 2) ? sin_poly(r, z) : cos_poly(z);
  return negative ? -v : v;
}

/* atan(t) for t >= 0 */
static float atan_positive(float t) {
  float base = 0.0f, z;
  if (t > 2.414213562373095f) { /* tan(3 pi / 8) */
    base = PIO2_F;
    t = -1.0f / t;
  } else if (t > 0.4142135623730950f) { /* tan(pi / 8) */
    base = PIO4_F;
    t = (t - 1.0f) / (t + 1.0f);
  }
  z = t * t;
  return base + ((((8.05374449538e-2f * z - 1.38776856032e-1f) * z + 1.99777106478e-1f) * z -
                  3.33329491539e-1f) * z * t + t);
}

float edubal_atan2f(float y, float x) {
  const float big = 3.0e38f;
  float ay = y < 0.0f ? -y : y, ax = x < 0.0f ? -x : x, a;
  if (is_nan(x) || is_nan(y)) return x + y;
  const int x_negative = signbit(x) != 0; /* -0 counts as negative, as in IEEE-754 atan2 */
  if (ay > big && ax > big) a = x_negative ? 3.0f * PIO4_F : PIO4_F; /* both infinite */
  else if (ax > big) a = x_negative ? PI_F : 0.0f;
  else if (ay > big || ax == 0.0f) a = ay == 0.0f ? (x_negative ? PI_F : 0.0f) : PIO2_F;
  else {
    a = atan_positive(ay / ax); /* ay / ax may be 0 or inf: atan_positive holds for both */
    if (x_negative) a = PI_F - a;
  }
  return signbit(y) ? -a : a;
}
