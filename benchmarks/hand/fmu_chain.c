/* A plain C co-simulation master for benchmarks/fmu.py: sine -> pid FMU -> motor FMU -> angle.
 *
 * The two FMUs are FMI 2.0 co-simulation FMUs already loaded and instantiated by the caller
 * (fmpy); this master gets the addresses of their fmi2SetReal / fmi2GetReal / fmi2DoStep
 * as loaded, and their instances, so that it calls the very code simwire's native engine
 * calls.  Per communication step k (t = t0 + k h) it makes the calls simwire's generated
 * loop makes, in the same order and with the same values:
 *
 *   output pass  v   = bias + amplitude sin(frequency t + phase)   (source.sine)
 *                pid:   fmi2SetReal(in, reference, measurement = v, 0, 0)   (early inputs:
 *                       the PID's output depends on them), fmi2GetReal(out) -> u
 *                motor: fmi2GetReal(its n_m_out outputs, angle first)  (no early inputs)
 *   record       angle[k]
 *   (k == n_steps: stop; the last communication point is recorded, not stepped from)
 *   updates      pid:   fmi2DoStep(t, h, fmi2True)
 *                motor: fmi2SetReal(voltage, load = u, 0)  (late inputs), fmi2DoStep(t, h, fmi2True)
 *
 * A status above fmi2Warning stops the run: the return value is then
 * 1 + k + (n_steps + 1) * (16 * call + status) (call 1..6: the calls in the order above), else 0.
 * Built by benchmarks/fmu.py with simwire.cbuild (the flags simwire builds its own C with).
 */

#include <math.h>
#include <stddef.h>
#include <stdint.h>

typedef int (*set_real_fn)(void *, const unsigned *, size_t, const double *);
typedef int (*get_real_fn)(void *, const unsigned *, size_t, double *);
typedef int (*do_step_fn)(void *, double, double, int);

/* F: addresses {pid SetReal, pid GetReal, pid DoStep, motor SetReal, motor GetReal, motor DoStep};
 * vr: value references {pid in, reference, measurement, out, motor voltage, load, then its
 * n_m_out outputs (angle first)}; sine: {amplitude, frequency, phase, bias};
 * angle: n_steps + 1 values. */
long fmu_chain(const uint64_t *F, void *pid, void *motor, const unsigned *vr, int n_m_out,
               const double *sine, long n_steps, double t0, double h, double *angle)
{
    const set_real_fn pid_set = (set_real_fn)(uintptr_t)F[0], motor_set = (set_real_fn)(uintptr_t)F[3];
    const get_real_fn pid_get = (get_real_fn)(uintptr_t)F[1], motor_get = (get_real_fn)(uintptr_t)F[4];
    const do_step_fn pid_step = (do_step_fn)(uintptr_t)F[2], motor_step = (do_step_fn)(uintptr_t)F[5];
    const unsigned *pid_in = vr, *pid_out = vr + 3, *m_in = vr + 4, *m_out = vr + 6;
    const double amplitude = sine[0], frequency = sine[1], phase = sine[2], bias = sine[3];
    double pin[3] = {0.0, 0.0, 0.0}, min[2] = {0.0, 0.0}, mout[16], u;
    int st;
    if (n_m_out < 1 || n_m_out > 16) return -1;
#define CHECK(call) if (st > 1) return 1 + k + (n_steps + 1) * (16 * (call) + st)
    for (long k = 0;; ++k) {
        const double t = t0 + k * h;
        pin[0] = bias + amplitude * sin(frequency * t + phase);
        st = pid_set(pid, pid_in, 3, pin); CHECK(1);
        st = pid_get(pid, pid_out, 1, &u); CHECK(2);
        st = motor_get(motor, m_out, (size_t)n_m_out, mout); CHECK(3);
        angle[k] = mout[0];
        if (k == n_steps) break;
        st = pid_step(pid, t, h, 1); CHECK(4);
        min[0] = u;
        st = motor_set(motor, m_in, 2, min); CHECK(5);
        st = motor_step(motor, t, h, 1); CHECK(6);
    }
#undef CHECK
    return 0;
}
