/* ------------------------------------------------------------------------ instance */
/* Everything below up to the FMI API is the same for FMI 2.0 and 3.0 (fmu2_cs.c and
   fmu3_cs.c paste it after their own prelude, which defines: Status, ST_OK, ST_ERROR (the
   version's status type), ValueRef, Host (the instance's callbacks) and host_log(),
   VR_LAST (the last value reference fmi*GetReal/Float64 reads), FMI_STOP_CALL (the call
   that sets the stop time), FMI_EXIT_CALL (the one that ends initialization),
   DOSTEP_AFTER_INIT_ONLY (do_step refused before it), FMI_SIZE_CALL (the serialized state
   size call), SERIAL_MAGIC, SNAPSHOT_TAG, SERIAL_KIND (what a serialized state is called),
   GUID_WORD (what the GUID is called) and REAL_TYPE (the one variable type)). */
typedef struct {
    /* the FMU state: everything the calls below evolve, up to `host` (get_state copies
       these STATE_BYTES as they are) */
    double r[NVARS + 1];     /* FMU variables by value reference: inputs, outputs, parameters */
    double x[N_X + 1];        /* continuous states (integrated by the solver) */
    double xd[N_XD + 1];      /* discrete states (updated on sample hits) */
    double s[N_S + 1];        /* every block's output signals */
    double p[N_P + 1];        /* the blocks' parameter rows; an FMU input is its block's row */
    double t0;               /* time of step index 0 */
    double off;              /* past the grid point k after a partial step: 0 <= off < H_STEP */
    double stop;             /* FMI_STOP_CALL's stop time (INFINITY: none) */
    long k;                  /* current step index: t = t0 + k * H_STEP + off */
    long fail[5];            /* a failed step: code, step, block, block's code, time bits */
    /* the grid point k as a partial step left it (off > 0), for completing step k with
       one whole step (see do_step): states and signals before the step's output pass and
       discrete updates, and the variables (inputs, parameters) as they were then */
    double gx[N_X + 1];
    double gxd[N_XD + 1];
    double gs[N_S + 1];
    double gr[NVARS + 1];
    int kept;                /* gx .. gr hold the grid point k (else: none kept) */
    int dirty;               /* outputs must be recomputed before they are read */
    int stepping;            /* after fmi*ExitInitializationMode */
    int failed;              /* a block failed or a state became non-finite: no more steps */
    int ended;               /* 1 + the stop block (STOP_NAME) that ended the simulation at now() */
    /* the instance (not part of the state) */
    Host host;
    char name[256];
    int logging;
} Model;

#define STATE_BYTES offsetof(Model, host)

/* the current time: the grid point k, and the partial step past it */
static double now(const Model *m) { return m->t0 + m->k * H_STEP + m->off; }

/* the message formatted here, to the host's logger (status ST_OK only with logging on) */
static void logmsg(Model *m, Status status, const char *category, const char *fmt, ...)
{
    char text[1024];
    va_list args;
    if (!m || !host_can_log(&m->host) || (status == ST_OK && !m->logging)) return;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    host_log(&m->host, m->name, status, category, text);
}

/* the settable parameters into their parameter columns */
static void apply_params(Model *m)
{
${apply}
}

/* the initial states, with the settable parameters that are initial states */
static void initial_states(Model *m)
{
    memcpy(m->x, X0, sizeof(double) * N_X);
    memcpy(m->xd, XD0, sizeof(double) * N_XD);
${initial}
}

/* the FMU inputs into their blocks' parameter columns */
static void gather_inputs(Model *m)
{
${gather}
}

/* the outputs of the output pass into the FMU output variables */
static void publish_outputs(Model *m)
{
${publish}
}

/* the first of the diagram's stop blocks (sink.stop) with a nonzero (or NaN) input element
   after the output pass of a grid point, 1-based; 0: none */
static int stop_requested(const Model *m)
{
${stops}
    return 0;
}

/* a nonzero status of the step functions: say which block failed, and when */
static Status failure(Model *m, const char *where)
{
    double when;
    long b = m->fail[2];
    memcpy(&when, &m->fail[4], sizeof when);
    m->failed = 1;
    if (b >= 0 && b < NBLOCKS)
        logmsg(m, ST_ERROR, "logStatusError", "%s: block '%s' (%s) failed with code %ld at t = %.10g s "
               "(step %ld)", where, BLOCK_NAME[b], BLOCK_TYPE[b], m->fail[3], when, m->fail[1]);
    else
        logmsg(m, ST_ERROR, "logStatusError", "%s failed with code %ld at step %ld", where, m->fail[0],
               m->fail[1]);
    return ST_ERROR;
}

/* the output pass at the current time, from the inputs as they are now: on the grid the
   step's (discrete blocks on their hits), between grid points the blocks with a sample time
   held */
static Status output_pass(Model *m)
{
    int st;
    gather_inputs(m);
    st = m->off > 0.0 ? simwire_held(m->k, now(m), m->x, m->xd, m->s, m->p, m->fail)
                      : simwire_outputs(m->k, m->t0, H_STEP, m->x, m->xd, m->s, m->p, m->fail);
    if (st) return failure(m, "output pass");
    publish_outputs(m);
    m->dirty = 0;
    return ST_OK;
}

static void reset_values(Model *m)
{
    memcpy(m->r, START, sizeof(double) * NVARS);
    memcpy(m->p, P0, sizeof(double) * N_P);
    memcpy(m->s, S0, sizeof(double) * N_S);
    memset(m->fail, 0, sizeof m->fail);
    apply_params(m);
    initial_states(m);
    m->t0 = T0;
    m->off = 0.0;
    m->stop = INFINITY;
    m->k = 0;
    m->kept = 0;
    m->dirty = 1;
    m->stepping = 0;
    m->failed = 0;
    m->ended = 0;
    (void) simwire_nx; (void) simwire_nxd; (void) simwire_ns;
}

/* a new instance at its start values (NULL: out of memory); the caller sets its host */
static Model *new_model(const char *name, int logging)
{
    Model *m = (Model *) calloc(1, sizeof(Model));
    if (!m) return NULL;
    snprintf(m->name, sizeof m->name, "%s", name ? name : MODEL_NAME);
    m->logging = logging;
    reset_values(m);
    return m;
}

/* the start and stop times: the step grid starts at the start time; a stop time off the
   grid is reached by a partial step (see do_step) */
static Status setup_times(Model *m, double start, int stopDefined, double stop, const char *where)
{
    if (!isfinite(start) || (stopDefined && !(stop >= start))) {
        logmsg(m, ST_ERROR, "logStatusError", "%s: start time %.17g s, stop time %.17g s", where, start,
               stop);
        return ST_ERROR;
    }
    m->t0 = start;
    m->k = 0;
    m->off = 0.0;
    m->kept = 0;
    m->stop = stopDefined ? stop : INFINITY;
    return ST_OK;
}

static void enter_initialization(Model *m)
{
    apply_params(m);
    initial_states(m);
    m->dirty = 1;
}

static void exit_initialization(Model *m)
{
    apply_params(m);
    initial_states(m);
    memcpy(m->s, S0, sizeof(double) * N_S);
    m->dirty = 1;
    m->stepping = 1;
}

/* the variables 0 .. VR_LAST (VR_LAST == NVARS: the time), the outputs' output pass first */
static Status get_reals(Model *m, const ValueRef vr[], size_t nvr, double value[], const char *where)
{
    size_t i;
    if (m->dirty && !m->failed && output_pass(m) != ST_OK) return ST_ERROR;
    for (i = 0; i < nvr; i++) {
        if (vr[i] > VR_LAST) {
            logmsg(m, ST_ERROR, "logStatusError", "%s: no variable with value reference %u", where,
                   (unsigned) vr[i]);
            return ST_ERROR;
        }
        value[i] = vr[i] == NVARS ? now(m) : m->r[vr[i]];
    }
    return ST_OK;
}

/* inputs and settable parameters (a parameter fixed at export only to its value) */
static Status set_reals(Model *m, const ValueRef vr[], size_t nvr, const double value[], const char *where)
{
    size_t i;
    int params = 0;
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= NVARS || (vr[i] >= NU && vr[i] < NU + NY)) {
            logmsg(m, ST_ERROR, "logStatusError", "%s: value reference %u is not an input or a parameter",
                   where, (unsigned) vr[i]);
            return ST_ERROR;
        }
        if (KIND[vr[i]] == 2 && value[i] != m->r[vr[i]]) {
            /* the block transforms it before its C sees it (or it shapes the C): fixed at export */
            logmsg(m, ST_ERROR, "logStatusError", "%s: parameter %s is fixed at export (%.17g); export "
                   "again with the new value (--set)", where, VAR_NAME[vr[i]], m->r[vr[i]]);
            return ST_ERROR;
        }
        m->r[vr[i]] = value[i];
        params |= KIND[vr[i]] == 1;
    }
    if (params) {
        apply_params(m);
        if (!m->stepping) initial_states(m);
    }
    m->dirty = 1;
    return ST_OK;
}

/* how close two times must be to be the same point: 1e-9 of the step (or of the
   communication step), plus the rounding of times this large */
static double tolerance(const Model *m, double t, double step)
{
    return 1e-9 * fmax(H_STEP, step) + 16.0 * DBL_EPSILON * (fabs(t) + fabs(m->t0));
}

/* the step functions' results: STEP_FAILED (m->fail says why), STEP_STOPPED (a stop block
   asks at the grid point k, where the instance stays: its output pass done, no step) */
#define STEP_FAILED 1
#define STEP_STOPPED 2

/* one whole step k -> k + 1 from the grid point k */
static int whole_step(Model *m)
{
    int stop;
    if (simwire_outputs(m->k, m->t0, H_STEP, m->x, m->xd, m->s, m->p, m->fail)) return STEP_FAILED;
    if ((stop = stop_requested(m)) != 0) { m->ended = stop; return STEP_STOPPED; }
    if (simwire_advance(m->k, m->t0, H_STEP, m->x, m->xd, m->s, m->p, m->fail)) return STEP_FAILED;
    m->k++;
    return 0;
}

/* the grid point k into gx .. gr: states, signals and the variables as they are now */
static void keep_grid(Model *m)
{
    memcpy(m->gx, m->x, sizeof m->gx);
    memcpy(m->gxd, m->xd, sizeof m->gxd);
    memcpy(m->gs, m->s, sizeof m->gs);
    memcpy(m->gr, m->r, sizeof m->gr);
    m->kept = 1;
}

/* the inputs and parameters bit for bit those kept with the grid point (the outputs,
   value references NU .. NU+NY-1, are not compared: the steps write them) */
static int same_as_kept(const Model *m)
{
    return m->kept && memcmp(m->r, m->gr, sizeof(double) * NU) == 0
        && memcmp(m->r + NU + NY, m->gr + NU + NY, sizeof(double) * NPAR) == 0;
}

/* a partial step of length dt from the current time (within step k): starting at the grid
   point, the grid point is kept (keep_grid), then the step's output pass and discrete
   updates come first, as in a whole step */
static int partial_step(Model *m, double dt)
{
    if (m->off == 0.0) {
        int stop;
        keep_grid(m);
        if (simwire_outputs(m->k, m->t0, H_STEP, m->x, m->xd, m->s, m->p, m->fail)) return STEP_FAILED;
        if ((stop = stop_requested(m)) != 0) { m->ended = stop; return STEP_STOPPED; }
        if (simwire_update(m->k, m->t0, H_STEP, m->x, m->xd, m->s, m->p, m->fail)) return STEP_FAILED;
    }
    return simwire_partial(m->k, now(m), dt, m->x, m->xd, m->s, m->p, m->fail) ? STEP_FAILED : 0;
}

/* complete step k from the point off the grid where the FMU is: when the inputs and
   parameters are those of the grid point k (bit for bit, kept by partial_step; FMI holds
   them over each communication step, so they then were the same all along), the whole
   step k -> k + 1 from the kept grid point, exactly as a run on the grid takes it;
   otherwise (they changed at a point off the grid, and hold from there) a partial step
   of the rest of step k */
static int complete_step(Model *m)
{
    int st;
    if (same_as_kept(m)) {
        memcpy(m->x, m->gx, sizeof m->gx);
        memcpy(m->xd, m->gxd, sizeof m->gxd);
        memcpy(m->s, m->gs, sizeof m->gs);
        m->off = 0.0;
        m->kept = 0;
        return whole_step(m);
    }
    m->kept = 0;
    if ((st = partial_step(m, H_STEP - m->off)) != 0) return st;
    m->k++;
    m->off = 0.0;
    return 0;
}

/* a step function's nonzero result `st` as do_step's status: the block's failure, or the
   end a stop block asked for */
static Status stepped(Model *m, int st, const char *where)
{
    if (st != STEP_STOPPED) return failure(m, where);
    m->dirty = 1;
    logmsg(m, ST_OK, "logAll", "%s: the stop block '%s' ends the simulation at t = %.17g s", where,
           STOP_NAME[m->ended - 1], now(m));
    return ST_DISCARD;
}

/* Any positive communication step: whole steps of H_STEP on the grid t0 + k * H_STEP, and
   partial steps to and from a communication point off the grid (a point within
   tolerance() of a grid point is that grid point).  A step ending at t_k + r advances
   whole steps to t_k, then a partial step r (held pass at its start, the solver's stages
   of length r, discrete states held), keeping the grid point k as it left it; the outputs
   there are the partial step's.  The next step first completes step k: with the inputs
   unchanged (bit for bit) since t_k, by one whole step from the kept grid point k, so that
   every grid point is exactly where a run on the grid is; with an input changed at t_k + r
   (it holds from there), by a partial step H_STEP - r; then it goes on on the grid.  From
   one point off the grid to another in step k: a partial step (the kept grid point stays
   valid while the inputs stay unchanged).  Inputs are held over the communication step.
   A stop block of the diagram asking at a grid point (its input nonzero after that point's
   output pass, as sink.stop ends a run) ends the simulation there: the instance stays at
   that grid point and do_step returns ST_DISCARD with m->ended set (FMI 2.0:
   fmi2GetBooleanStatus(fmi2Terminated) is then true, fmi2LastSuccessfulTime that time;
   FMI 3.0: terminateSimulation).  `where`: the fmi*DoStep calling. */
static Status do_step(Model *m, double t, double step, const char *where)
{
    const double target = t + step, tol = tolerance(m, target, step);
    double rem;
    long K, j;
    int st;
    if (m->failed) {
        logmsg(m, ST_ERROR, "logStatusError", "%s after a failed step", where);
        return ST_ERROR;
    }
    if (m->ended) {
        logmsg(m, ST_ERROR, "logStatusError", "%s after the stop block '%s' ended the simulation at t = "
               "%.17g s", where, STOP_NAME[m->ended - 1], now(m));
        return ST_ERROR;
    }
#if DOSTEP_AFTER_INIT_ONLY
    if (!m->stepping) {
        logmsg(m, ST_ERROR, "logStatusError", "%s before " FMI_EXIT_CALL, where);
        return ST_ERROR;
    }
#endif
    if (!(step > 0.0) || !isfinite(target)) {
        logmsg(m, ST_ERROR, "logStatusError", "%s: the communication step must be positive and finite, "
               "got %g s", where, step);
        return ST_ERROR;
    }
    if (fabs(t - now(m)) > tol) {
        logmsg(m, ST_ERROR, "logStatusError", "%s at t = %.17g s, but the FMU is at t = %.17g s", where, t,
               now(m));
        return ST_ERROR;
    }
    if (target > m->stop + tol) {
        logmsg(m, ST_ERROR, "logStatusError", "%s to t = %.17g s goes past the stop time %.17g s of "
               FMI_STOP_CALL, where, target, m->stop);
        return ST_ERROR;
    }
    /* the target as K whole steps from t0 and rem past the grid point K */
    K = lround((target - m->t0) / H_STEP);
    rem = target - (m->t0 + K * H_STEP);
    if (fabs(rem) <= tol) rem = 0.0;
    else if (rem < 0.0) { K--; rem += H_STEP; }
    if (rem >= H_STEP - tol) { K++; rem = 0.0; }
    gather_inputs(m);
    if (K < m->k || (K == m->k && rem <= m->off + tol)) {  /* within the tolerance of where it is */
        m->dirty = 1;
        return ST_OK;
    }
    if (m->off > 0.0) {
        if (!same_as_kept(m)) m->kept = 0;  /* an input changed off the grid: step k is split */
        if (K == m->k) {  /* from one point off the grid to another in the same step */
            if ((st = partial_step(m, rem - m->off)) != 0) return stepped(m, st, where);
            m->off = rem;
            goto done;
        }
        /* complete step k, ending on the grid point k + 1 */
        if ((st = complete_step(m)) != 0) return stepped(m, st, where);
    }
    while (m->k < K)
        if ((st = whole_step(m)) != 0) return stepped(m, st, where);
    if (rem > 0.0) {
        if ((st = partial_step(m, rem)) != 0) return stepped(m, st, where);
        m->off = rem;
    }
done:
    for (j = 0; j < N_X; j++) {
        if (!isfinite(m->x[j])) {
            logmsg(m, ST_ERROR, "logStatusError", "a state became non-finite before t = %g s", now(m));
            m->failed = 1;
            return ST_ERROR;
        }
    }
    m->dirty = 1;
    return ST_OK;
}

/* ------------------------------------------------------------------------ FMU state */
/* A state is a copy of the instance's STATE_BYTES (the Model fields before `host`), tagged
   with this FMU's GUID (instantiation token).  Serialized (for this same FMU binary: native
   byte order and layout):
     8 bytes  SERIAL_MAGIC          4 bytes  version SERIAL_VERSION
     4 bytes  sizeof(double)        8 bytes  the GUID's FNV-1a hash
     8 bytes  STATE_BYTES           STATE_BYTES bytes of state
     8 bytes  the FNV-1a hash of the state bytes                                       */
#define SERIAL_VERSION 3u  /* 2: with the kept grid point (gx .. kept); 3: with `ended` */
#define SERIAL_HEAD 32
#define SERIAL_SIZE (SERIAL_HEAD + STATE_BYTES + 8)

typedef struct {
    uint32_t tag;            /* SNAPSHOT_TAG while allocated */
    uint64_t guid;
    unsigned char bytes[STATE_BYTES];
} Snapshot;

static uint64_t fnv1a(const unsigned char *data, size_t n)
{
    uint64_t h = 1469598103934665603ull;
    size_t i;
    for (i = 0; i < n; i++) { h ^= data[i]; h *= 1099511628211ull; }
    return h;
}

static uint64_t guid_hash(void) { return fnv1a((const unsigned char *) MODEL_GUID, strlen(MODEL_GUID)); }

/* the snapshot behind a state handle, or NULL (logged) when it is not one of this FMU's */
static Snapshot *snapshot(Model *m, void *s, const char *where)
{
    Snapshot *snap = (Snapshot *) s;
    if (!snap || snap->tag != SNAPSHOT_TAG || snap->guid != guid_hash()) {
        logmsg(m, ST_ERROR, "logStatusError", "%s: not an FMU state of %s (%s)", where, MODEL_NAME,
               snap ? "another FMU's or freed" : "NULL");
        return NULL;
    }
    return snap;
}

/* *s itself when it is a state already (overwritten), else a new one */
static Snapshot *state_to_write(Model *m, void **s, const char *where)
{
    Snapshot *snap;
    if (!s) {
        logmsg(m, ST_ERROR, "logStatusError", "%s: no place for the state (NULL)", where);
        return NULL;
    }
    if (*s) return snapshot(m, *s, where);
    snap = (Snapshot *) calloc(1, sizeof(Snapshot));
    if (!snap) {
        logmsg(m, ST_ERROR, "logStatusError", "%s: out of memory", where);
        return NULL;
    }
    snap->tag = SNAPSHOT_TAG;
    snap->guid = guid_hash();
    *s = snap;
    return snap;
}

static Status get_state(Model *m, void **s, const char *where)
{
    Snapshot *snap = state_to_write(m, s, where);
    if (!snap) return ST_ERROR;
    memcpy(snap->bytes, m, STATE_BYTES);
    return ST_OK;
}

static Status set_state(Model *m, void *s, const char *where)
{
    Snapshot *snap = snapshot(m, s, where);
    if (!snap) return ST_ERROR;
    memcpy(m, snap->bytes, STATE_BYTES);
    return ST_OK;
}

static Status free_state(Model *m, void **s, const char *where)
{
    Snapshot *snap;
    if (!s || !*s) return ST_OK;
    if (!(snap = snapshot(m, *s, where))) return ST_ERROR;
    snap->tag = 0;
    free(snap);
    *s = NULL;
    return ST_OK;
}

static Status state_size(Model *m, void *s, size_t *n, const char *where)
{
    if (!snapshot(m, s, where)) return ST_ERROR;
    *n = SERIAL_SIZE;
    return ST_OK;
}

static Status serialize_state(Model *m, void *s, unsigned char *out, size_t n, const char *where)
{
    Snapshot *snap = snapshot(m, s, where);
    uint32_t version = SERIAL_VERSION, width = sizeof(double);
    uint64_t bytes = STATE_BYTES, sum;
    if (!snap) return ST_ERROR;
    if (!out || n < SERIAL_SIZE) {
        logmsg(m, ST_ERROR, "logStatusError", "%s: the buffer holds %lu bytes, the state needs %lu ("
               FMI_SIZE_CALL ")", where, (unsigned long) n, (unsigned long) SERIAL_SIZE);
        return ST_ERROR;
    }
    memset(out, 0, SERIAL_HEAD);
    memcpy(out, SERIAL_MAGIC, 8);
    memcpy(out + 8, &version, 4);
    memcpy(out + 12, &width, 4);
    memcpy(out + 16, &snap->guid, 8);
    memcpy(out + 24, &bytes, 8);
    memcpy(out + SERIAL_HEAD, snap->bytes, STATE_BYTES);
    sum = fnv1a(snap->bytes, STATE_BYTES);
    memcpy(out + SERIAL_HEAD + STATE_BYTES, &sum, 8);
    return ST_OK;
}

static Status deserialize_state(Model *m, const unsigned char *in, size_t n, void **s, const char *where)
{
    uint32_t version, width;
    uint64_t guid, bytes, sum;
    Snapshot *snap;
    const char *why = NULL;
    if (!in || n != SERIAL_SIZE) why = "its size is not this FMU's state size";
    else if (memcmp(in, SERIAL_MAGIC, 8) != 0) why = "it is not a serialized " SERIAL_KIND;
    if (!why) {
        memcpy(&version, in + 8, 4);
        memcpy(&width, in + 12, 4);
        memcpy(&guid, in + 16, 8);
        memcpy(&bytes, in + 24, 8);
        memcpy(&sum, in + SERIAL_HEAD + STATE_BYTES, 8);
        if (version != SERIAL_VERSION || width != sizeof(double)) why = "another version of the format";
        else if (guid != guid_hash()) why = "it is another FMU's state (" GUID_WORD ")";
        else if (bytes != STATE_BYTES) why = "its state size is not this FMU's";
        else if (sum != fnv1a(in + SERIAL_HEAD, STATE_BYTES)) why = "its checksum does not match (corrupted)";
    }
    if (why) {
        logmsg(m, ST_ERROR, "logStatusError", "%s: %lu bytes refused: %s (%s expects %lu bytes)", where,
               (unsigned long) n, why, MODEL_NAME, (unsigned long) SERIAL_SIZE);
        return ST_ERROR;
    }
    if (!(snap = state_to_write(m, s, where))) return ST_ERROR;
    memcpy(snap->bytes, in + SERIAL_HEAD, STATE_BYTES);
    return ST_OK;
}

/* a variable type the FMU has none of: fine with no value references asked for */
static Status none(Model *m, size_t nvr, const char *what)
{
    if (nvr == 0) return ST_OK;
    logmsg(m, ST_ERROR, "logStatusError", "%s: %s has " REAL_TYPE " variables only", what, MODEL_NAME);
    return ST_ERROR;
}
