/*
 * edubal_math.h - the float functions of the firmware (sine, cosine, two-argument arc
 * tangent) in portable C: only +, -, *, / and comparisons, each rounded once by IEEE-754
 * single precision, so every target computes the same bits - the emulator's host build, the
 * Cortex-M4F in QEMU and the robot - whatever its C library's sinf/cosf/atan2f would return
 * (glibc and newlib differ in the last bit; TI's run-time library is a third one).
 *
 * Cephes' single-precision polynomials (S. L. Moshier, public domain): reduction by pi/4 in
 * three parts for sine and cosine, by tan(pi/8) and tan(3pi/8) for the arc tangent. Error
 * measured against double-precision libm by tests/test_pil.py (docs/firmware.md).
 * The double build (EDUBAL_REAL=double) uses libm's sin, cos and atan2 instead.
 */
#ifndef EDUBAL_MATH_H
#define EDUBAL_MATH_H

/* sin(x), cos(x) [x in rad]. |x| beyond EDUBAL_TRIG_RANGE (51471 rad: the reduction is exact
 * up to there) gives sin 0 and cos 1; inf and NaN give NaN. */
#define EDUBAL_TRIG_RANGE 51471.0f
float edubal_sinf(float x);
float edubal_cosf(float x);
/* atan2(y, x) in [-pi, pi], the quadrant of (x, y); NaN if either is NaN; infinities as
 * IEEE-754's atan2 treats them. */
float edubal_atan2f(float y, float x);

#endif /* EDUBAL_MATH_H */
