/* motor_pid's closed loop written out by hand: the best plain C of the same arithmetic.
 *
 * Unit-feedback position loop: step reference r(t) (0 before t_step, 1 from it on),
 * e = r - theta, PID u = kp e + I + kd N (e - f) (integral state I' = ki e, derivative
 * filter state f' = N (e - f), i.e. kd s/(1 + s/N)), DC motor L di/dt = u - R i - Kb w,
 * J dw/dt = Km i - B w, dtheta/dt = w.  State x = [i, w, theta, I, f], zero at t = 0.
 * Classic RK4 at step h; theta is recorded before every step (n_steps + 1 values).
 *
 * P = {J, B, Km, Kb, R, L, ki, kd, N, t_step} (the arguments P_); kp is per member.
 * Built by benchmarks/master.py with simwire.cbuild (the flags simwire builds its own C with).
 */

#define NX 5

/* ftz != 0: flush subnormal results and operands to zero (MXCSR FTZ|DAZ) inside the call
 * only, restored on return (MXCSR is per thread).  Near t = 5 s this loop's rounding
 * settles theta exactly on the reference (e = 0), and the filter state f then decays
 * geometrically into subnormal numbers (2.5e-323), which x86 computes ~100x slower; a
 * hand coder would flush them.  Without SSE the flag does nothing. */
#if defined(__SSE2__) || defined(__x86_64__)
#include <xmmintrin.h>
#define FTZ_BEGIN(ftz) unsigned int csr_ = _mm_getcsr(); if (ftz) _mm_setcsr(csr_ | 0x8040u)
#define FTZ_END() _mm_setcsr(csr_)
#else
#define FTZ_BEGIN(ftz) (void)(ftz)
#define FTZ_END() ((void)0)
#endif

/* Q = {1/J, B, Km, Kb, R, 1/L, ki, kd N, N, t_step} (see constants()): 1/L and 1/J are
 * multiplied, not divided by (a divide is ~15 cycles of latency), kd N is formed once. */
static inline void rhs(const double *restrict Q, double kp, double r, const double *restrict x,
                       double *restrict dx)
{
    const double iJ = Q[0], B = Q[1], Km = Q[2], Kb = Q[3], R = Q[4], iL = Q[5];
    const double ki = Q[6], kdN = Q[7], N = Q[8];
    double e = r - x[2];
    double u = kp * e + x[3] + kdN * (e - x[4]);
    dx[0] = (u - R * x[0] - Kb * x[1]) * iL;
    dx[1] = (Km * x[0] - B * x[1]) * iJ;
    dx[2] = x[1];
    dx[3] = ki * e;
    dx[4] = N * (e - x[4]);
}

static void constants(const double *P, double *Q)
{
    Q[0] = 1.0 / P[0]; Q[1] = P[1]; Q[2] = P[2]; Q[3] = P[3]; Q[4] = P[4];
    Q[5] = 1.0 / P[5]; Q[6] = P[6]; Q[7] = P[7] * P[8]; Q[8] = P[8]; Q[9] = P[9];
}

static inline double ref(const double *Q, double t) { return t >= Q[9] ? 1.0 : 0.0; }

static inline void rk4_step(const double *restrict Q, double kp, double t, double h, double *restrict x)
{
    double k1[NX], k2[NX], k3[NX], k4[NX], s[NX];
    const double r0 = ref(Q, t), rh = ref(Q, t + 0.5 * h), r1 = ref(Q, t + h);
    int j;
    rhs(Q, kp, r0, x, k1);
    for (j = 0; j < NX; j++) s[j] = x[j] + 0.5 * h * k1[j];
    rhs(Q, kp, rh, s, k2);
    for (j = 0; j < NX; j++) s[j] = x[j] + 0.5 * h * k2[j];
    rhs(Q, kp, rh, s, k3);
    for (j = 0; j < NX; j++) s[j] = x[j] + h * k3[j];
    rhs(Q, kp, r1, s, k4);
    for (j = 0; j < NX; j++) x[j] = x[j] + (h / 6.0) * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
}

/* Members one after another; y is member-major: y[b * (n_steps + 1) + k]. */
void motor_pid_serial(long n_steps, double h, int batch, const double *restrict kp,
                      const double *restrict P_, double *restrict y, int ftz)
{
    FTZ_BEGIN(ftz);
    double P[10];
    constants(P_, P);
    for (int b = 0; b < batch; b++) {
        double x[NX] = {0.0, 0.0, 0.0, 0.0, 0.0};
        double *yb = y + (long)b * (n_steps + 1);
        for (long k = 0; k < n_steps; k++) {
            yb[k] = x[2];
            rk4_step(P, kp[b], (double)k * h, h, x);
        }
        yb[n_steps] = x[2];
    }
    FTZ_END();
}

/* Members side by side (the step loop outside, the member loop inside); states in
 * x[j * nb + b] (structure of arrays, nb members); y is time-major with leading dimension
 * ld: y[k * ld + b] (ld = the whole batch, so that threads can fill column blocks). */
void motor_pid_soa(long n_steps, double h, int nb, const double *restrict kp,
                   const double *restrict P_, double *restrict x, double *restrict y, long ld, int ftz)
{
    FTZ_BEGIN(ftz);
    double P[10];
    constants(P_, P);
    for (long k = 0; k <= n_steps; k++) {
        double *yk = y + k * ld;
        for (int b = 0; b < nb; b++) yk[b] = x[2 * nb + b];
        if (k == n_steps) break;
        const double t = (double)k * h;
        for (int b = 0; b < nb; b++) {
            double xb[NX];
            for (int j = 0; j < NX; j++) xb[j] = x[j * nb + b];
            rk4_step(P, kp[b], t, h, xb);
            for (int j = 0; j < NX; j++) x[j * nb + b] = xb[j];
        }
    }
    FTZ_END();
}

/* The same RK4 step collapsed into matrices (x+ = Phi x + G0 r(t) + Gh r(t+h/2) + G1 r(t+h),
 * Phi and G from benchmarks/master.py's rk4_collapsed), members one after another:
 * Phi[b * 25 + 5 i + j], G[b * 15 + 5 c + i] (c = 0, 1/2, 1), y member-major as above;
 * only Q[9] (t_step) of Q is read. */
void motor_pid_collapsed(long n_steps, double h, int batch, const double *restrict Phi,
                         const double *restrict G, const double *restrict Q, double *restrict y, int ftz)
{
    FTZ_BEGIN(ftz);
    for (int b = 0; b < batch; b++) {
        const double *F = Phi + (long)b * NX * NX, *G0 = G + (long)b * 3 * NX;
        const double *Gh = G0 + NX, *G1 = G0 + 2 * NX;
        double x[NX] = {0.0, 0.0, 0.0, 0.0, 0.0}, g[NX] = {0.0, 0.0, 0.0, 0.0, 0.0};
        double last[3] = {-1.0, -1.0, -1.0};
        double *yb = y + (long)b * (n_steps + 1);
        for (long k = 0; k < n_steps; k++) {
            const double t = (double)k * h;
            const double r0 = ref(Q, t), rh = ref(Q, t + 0.5 * h), r1 = ref(Q, t + h);
            yb[k] = x[2];
            if (r0 != last[0] || rh != last[1] || r1 != last[2]) {
                for (int i = 0; i < NX; i++) g[i] = r0 * G0[i] + rh * Gh[i] + r1 * G1[i];
                last[0] = r0; last[1] = rh; last[2] = r1;
            }
            double xn[NX];
            for (int i = 0; i < NX; i++) {
                double acc = g[i];
                for (int j = 0; j < NX; j++) acc += F[NX * i + j] * x[j];
                xn[i] = acc;
            }
            for (int i = 0; i < NX; i++) x[i] = xn[i];
        }
        yb[n_steps] = x[2];
    }
    FTZ_END();
}
