"""Shared layout constants of the packed closed loop.

Every closed-loop family is packed into plain arrays: ``p`` (float64 parameters), ``ip``
(int64 sizes, kinds and offsets), the state ``x`` and the step memory ``m``.  The first
:data:`IP_HEADER` entries of ``ip`` are read by the engine; the rest belong to the family.
"""

FAMILY_CHEN2016 = 0
FAMILY_LIU2016 = 1

IP_FAMILY = 0
IP_NX = 1  # closed-loop state size
IP_NM = 2  # step-memory size
IP_NSIG = 3  # number of recorded signals
IP_CTRL_LO = 4  # controller states occupy x[lo:hi] (discretised in sampled mode)
IP_CTRL_HI = 5
IP_NW = 6  # work-array size
IP_PLANT_FN = 7  # address of the plant's compiled function (dynsurf.core.fnptr)
IP_NSW = 8  # number of switching functions whose sign changes the kernel locates (0: none)
IP_HEADER = 9

# status codes, info = [code, time, index, value]
OK = 0
DIVERGED = 1
BOUND_VIOLATION = 2
SINGULAR = 3
INVALID_STEP = 4
NOT_RUN = 5  # a batch run never started (an earlier run's input was invalid)
INVALID_INPUT = 6  # a batch run whose overrides were invalid (simulate_batch on_error="record")

STATUS_NAMES = {
    OK: "ok",
    DIVERGED: "diverged",
    BOUND_VIOLATION: "bound violated",
    SINGULAR: "singular control law",
    INVALID_STEP: "invalid step",
    NOT_RUN: "not run",
    INVALID_INPUT: "invalid input",
}

# metric accumulator columns
ACC_INT = 0  # ∫x dt
ACC_ABS = 1  # ∫|x| dt
ACC_SQ = 2  # ∫x² dt
ACC_TABS = 3  # ∫t|x| dt
ACC_MAX = 4  # max |x|
ACC_WIN_SQ = 5  # ∫x² dt over t ≥ t_window
ACC_WIN_LEN = 6  # length of the window covered
ACC_SIZE = 7
