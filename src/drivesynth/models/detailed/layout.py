"""Index layout shared by the compiled H_M kernel and the Python side.

The compiled kernel sees a vehicle as one flat float64 array ``P`` (scalars
first, then the lookup tables at the offsets below), the continuous state as
``x``, the discrete state as an int64 array ``mode`` (one field per FSM of the
paper), the per-FSM memory as ``mem`` and the exogenous inputs as ``u``.
Everything here is a plain integer constant so numba folds it, except the Python-side names of the
FSM states (:func:`fsm_states`, :func:`state_name`): the gearbox FSM has one state per gear of the
vehicle, -1 (reverse), 0 (neutral) and 1..N, so its states follow the vehicle's gear count.  The
kernel needs no gear count: the gear is an index into the ratio table of ``P`` (``RATIO_OFF``, N + 2
entries), and every gear a run requests is checked against the vehicle before it starts.
"""

from drivesynth.spec.gears import gear_name

__all__ = ["OMEGA_E", "OMEGA_CLUTCH", "ALPHA_SPRINGS", "OMEGA_P", "ALPHA_P", "OMEGA_DIFF", "ALPHA_B", "OMEGA_B",
           "ALPHA_DW", "OMEGA_W", "ALPHA_TIRE", "OMEGA_V", "NS", "W_IN", "W_DISS", "W_TIRE", "W_SLOPE", "NX",
           "STATE_NAMES", "STATE_UNITS", "STATE_DESCRIPTIONS", "M_CLUTCH", "M_SPRINGS", "M_SUSP", "M_GEAR",
           "M_BACKLASH", "M_TIRE", "NM", "CLUTCH_OPEN", "CLUTCH_SLIP", "CLUTCH_CLOSE", "TIRE_START", "TIRE_ONE",
           "TIRE_TWO", "TIRE_THREE", "TIRE_FOUR", "FSM_NAMES", "FIXED_FSM_STATES", "CLUTCH_STATES",
           "gearbox_states", "fsm_states", "state_name", "MEM_SLIP_SIGN", "MEM_TIRE_A0",
           "MEM_TIRE_T0", "MEM_W_RESET", "NMEM", "U_TE", "U_TENG", "U_TBRAKE", "U_SLOPE", "U_PCLUTCH", "U_GEAR", "NU",
           "INPUT_NAMES", "INPUT_UNITS", "G_SPR_LO", "G_SPR_HI", "G_SUSP_LO", "G_SUSP_HI", "G_BL_LO", "G_BL_HI",
           "G_TIRE_A", "G_TIRE_B", "G_CLUTCH", "NG", "GUARD_FSM", "J_E", "J_CLUTCH", "CLUTCH_CAP", "MU_S",
           "STICK_BAND", "J_P", "K_P", "B_P", "B_PS", "J_HAT", "B_HAT", "J_B", "K_LOW", "K_HIGH", "ALPHA_1", "B_LOW",
           "B_HIGH", "K_SMA", "B_SMA", "ALPHA_BL", "J_W", "B_W", "K_LIN", "K_HYST", "ALPHA_L", "B_T", "R_EFF", "J_V",
           "M_V", "G_ACC", "AIR_COEF", "T_ROLL", "V_EPS", "FR_NW", "FR_NT", "FR_OFF", "MU_N", "MU_OFF", "SPR_OFF",
           "RATIO_OFF", "NSCALAR"]

# --- continuous state x (Sec. 2): 12 states + energy accumulators -----------
OMEGA_E = 0        # crankshaft speed omega_e [rad/s]                 eq. 2
OMEGA_CLUTCH = 1   # clutch plate speed omega_clutch [rad/s]          eq. 6
ALPHA_SPRINGS = 2  # clutch springs torsion alpha_springs [rad]       eq. 7
OMEGA_P = 3        # primary axle speed omega_p [rad/s]               eq. 10
ALPHA_P = 4        # primary axle torsion alpha_p [rad]               eq. 10
OMEGA_DIFF = 5     # differential speed omega_diff [rad/s]            eq. 10
ALPHA_B = 6        # cylinder block angle alpha_b [rad]               eq. 9
OMEGA_B = 7        # cylinder block speed omega_b [rad/s]             eq. 8
ALPHA_DW = 8       # alpha_diff - alpha_w, semi-axle torsion incl. backlash [rad]  eqs. 14-17
OMEGA_W = 9        # wheel group speed omega_w [rad/s]                eq. 18
ALPHA_TIRE = 10    # tire torsion alpha_tire [rad]                    eq. 19
OMEGA_V = 11       # vehicle speed omega_vehicle [rad/s]              eq. 24
NS = 12            # physical states (the paper's 12)
W_IN = 12          # integral of T_e * omega_e [J]
W_DISS = 13        # integral of all dissipated power [J]
W_TIRE = 14        # integral of the tire's elastic/hysteretic power [J]
W_SLOPE = 15       # integral of T_slope * omega_vehicle (potential energy) [J]
NX = 16

STATE_NAMES = (
    "omega_e", "omega_clutch", "alpha_springs", "omega_p", "alpha_p",
    "omega_diff", "alpha_b", "omega_b", "alpha_dw", "omega_w", "alpha_tire",
    "omega_vehicle",
)
STATE_UNITS = ("rad/s", "rad/s", "rad", "rad/s", "rad", "rad/s", "rad",
               "rad/s", "rad", "rad/s", "rad", "rad/s")
STATE_DESCRIPTIONS = (
    "crankshaft + flywheel speed (eq. 2)",
    "clutch plate speed (eq. 6)",
    "clutch damper springs torsion (eq. 7)",
    "gearbox primary axle speed (eq. 10)",
    "gearbox primary axle torsion (eq. 10)",
    "differential speed (eq. 10)",
    "cylinder block roll angle on the engine suspensions (eq. 9)",
    "cylinder block roll speed (eq. 8)",
    "alpha_diff - alpha_w: semi-axle torsion including the backlash gap (eqs. 14-17)",
    "wheel group speed (eq. 18)",
    "tire torsion (eq. 19)",
    "vehicle speed as a wheel-equivalent angular speed (eq. 24)",
)

# --- discrete state: one field per FSM ---------------------------------------
M_CLUTCH = 0    # 0 Open, 1 Slip, 2 Close                       (Fig. 8)
M_SPRINGS = 1   # clutch-spring segment 0..7                    (Fig. 11)
M_SUSP = 2      # 0 High1, 1 Low, 2 High2                       (eq. 9, Fig. 12)
M_GEAR = 3      # -1 reverse, 0 neutral, 1..N (the vehicle's)    (Fig. 13)
M_BACKLASH = 4  # 0 Coupled-Down, 1 Free, 2 Coupled-Up          (Fig. 14)
M_TIRE = 5      # 0 Start, 1 One, 2 Two, 3 Three, 4 Four        (Fig. 16)
NM = 6

CLUTCH_OPEN, CLUTCH_SLIP, CLUTCH_CLOSE = 0, 1, 2
TIRE_START, TIRE_ONE, TIRE_TWO, TIRE_THREE, TIRE_FOUR = 0, 1, 2, 3, 4

FSM_NAMES = ("clutch", "clutch_springs", "suspension", "gearbox", "backlash", "tire")
CLUTCH_STATES = {0: "Open", 1: "Slip", 2: "Close"}
#: the states of the FSMs whose size does not depend on the vehicle (all but the gearbox)
FIXED_FSM_STATES = {
    "clutch": CLUTCH_STATES,
    "clutch_springs": {i: f"segment {i + 1}" for i in range(8)},
    "suspension": {0: "High1", 1: "Low", 2: "High2"},
    "backlash": {0: "Coupled-Down", 1: "Free", 2: "Coupled-Up"},
    "tire": {0: "Start", 1: "One", 2: "Two", 3: "Three", 4: "Four"},
}


def gearbox_states(n_gears: int) -> dict:
    """The gearbox FSM's states (Fig. 13) of a gearbox with ``n_gears`` forward gears: -1 Reverse, 0 Neutral,
    1 1st .. N (N + 2 states)."""
    return {g: gear_name(g) for g in range(-1, int(n_gears) + 1)}


def fsm_states(n_gears: int) -> dict:
    """Every FSM's states (id -> name) in the order of :data:`FSM_NAMES`, the gearbox with ``n_gears`` forward
    gears."""
    return {name: gearbox_states(n_gears) if name == "gearbox" else FIXED_FSM_STATES[name] for name in FSM_NAMES}


def state_name(fsm: str, sid: int) -> str:
    """The name of state ``sid`` of FSM ``fsm`` (any gear of any gearbox; the id as text if unknown)."""
    if fsm == "gearbox":
        return gear_name(sid) if int(sid) >= -1 else str(int(sid))
    return FIXED_FSM_STATES[fsm].get(int(sid), str(int(sid)))

# --- FSM memory (floats that a mode carries) ---------------------------------
MEM_SLIP_SIGN = 0   # +1 / -1: direction of slip while in Slip
MEM_TIRE_A0 = 1     # alpha_0 of the active tire branch (eqs. 21-22) [rad]
MEM_TIRE_T0 = 2     # T_0 of the active tire branch [N m]
MEM_W_RESET = 3     # energy removed by impulsive resets (lock-up, synchroniser) [J]
NMEM = 4

# --- exogenous inputs u (held over a sample) ---------------------------------
U_TE = 0        # engine average torque T_e [N m]
U_TENG = 1      # engine temperature t_engine [degC]
U_TBRAKE = 2    # brake torque T_brake [N m]
U_SLOPE = 3     # road slope P% [%]
U_PCLUTCH = 4   # clutch plate pressure P_clutch [Pa]
U_GEAR = 5      # gear lever request (-1, 0, 1..N)
NU = 6
INPUT_NAMES = ("T_e", "t_engine", "T_brake", "slope", "P_clutch", "gear")
INPUT_UNITS = ("N m", "degC", "N m", "%", "Pa", "1")

# --- guard slots (g >= 0 inside the current mode) ----------------------------
G_SPR_LO, G_SPR_HI = 0, 1
G_SUSP_LO, G_SUSP_HI = 2, 3
G_BL_LO, G_BL_HI = 4, 5
G_TIRE_A, G_TIRE_B = 6, 7
G_CLUTCH = 8
NG = 9
GUARD_FSM = (M_SPRINGS, M_SPRINGS, M_SUSP, M_SUSP, M_BACKLASH, M_BACKLASH,
             M_TIRE, M_TIRE, M_CLUTCH)

# --- scalar parameters in P --------------------------------------------------
J_E = 0
J_CLUTCH = 1
CLUTCH_CAP = 2        # n_s (2 pi / 3) (R_ext^3 - R_int^3): torque per Pa per unit mu [N m / Pa]
MU_S = 3
STICK_BAND = 4
J_P = 5
K_P = 6
B_P = 7
B_PS = 8
J_HAT = 9             # eq. 11 (in input/output speed-ratio convention)
B_HAT = 10
J_B = 11
K_LOW = 12
K_HIGH = 13
ALPHA_1 = 14
B_LOW = 15
B_HIGH = 16
K_SMA = 17            # eq. 13
B_SMA = 18
ALPHA_BL = 19         # backlash half gap (the paper's alpha)
J_W = 20
B_W = 21
K_LIN = 22
K_HYST = 23
ALPHA_L = 24
B_T = 25
R_EFF = 26
J_V = 27              # eq. 25
M_V = 28
G_ACC = 29
AIR_COEF = 30         # 0.5 rho C_x A R_eff^3 (eq. 27)
T_ROLL = 31           # c_roll M_v g R_eff ("Constant" of eq. 23)
V_EPS = 32            # regularisation speed of Coulomb terms (rolling, brake) [rad/s]
# lookup-table bookkeeping: offsets and sizes of the tables stored after the scalars
FR_NW = 33            # friction table: number of speed points
FR_NT = 34            # number of temperature points
FR_OFF = 35           # offset of speeds, then temperatures, then torques row-major (temp, speed)
MU_N = 36
MU_OFF = 37           # offset of slip speeds, then mu_d values
SPR_OFF = 38          # offset of 7 breakpoints, 8 stiffnesses, 8 dampings, 8 torque offsets
RATIO_OFF = 39        # offset of the N + 2 overall ratios r = tau_i tau_diff for gears -1, 0, 1..N
NSCALAR = 40
