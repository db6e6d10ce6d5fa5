"""Index layout of the reduced hybrid model H_m (paper Sec. 4).

Continuous state (integrated): the paper's three states of eq. 42 plus the
clutch-plate speed, which is a state of its own while the clutch is Open or
slips (eq. 34) and equals omega_e while it is Close (both are carried, as in
H_M, with equal derivatives), then three energy accumulators.

The discrete state, the FSM memory and the inputs use H_M's layout
(``drivesynth.models.detailed.layout``: ``mode[M_CLUTCH]``, ``mode[M_GEAR]``,
``mem[MEM_SLIP_SIGN]``, ``mem[MEM_W_RESET]``, ``u[U_TE]`` ...), so that the
event log, the result and the controller interface are the same; the FSMs H_m
does not have (clutch springs, suspension, backlash, tire) hold ``ABSENT``.
"""

__all__ = ["ALPHA_T", "OMEGA_E", "OMEGA_C", "OMEGA_V", "NS", "W_IN", "W_DISS", "W_SLOPE", "NX", "STATE_NAMES",
           "STATE_UNITS", "SS_STATES", "SS_INPUTS", "SS_OUTPUTS", "ABSENT", "G_CLUTCH", "NG"]

ALPHA_T = 0     # driveline torsion at the wheel side alpha_t [rad]             eq. 35
OMEGA_E = 1     # crankshaft + flywheel speed omega_e [rad/s]                   eq. 29
OMEGA_C = 2     # clutch plate + primary axle speed omega_clutch [rad/s]        eq. 34
OMEGA_V = 3     # vehicle + wheels + differential speed omega_v [rad/s]         eq. 39
NS = 4
W_IN = 4        # integral of T_e omega_e [J]
W_DISS = 5      # integral of every dissipated power [J]
W_SLOPE = 6     # integral of T_slope omega_v (potential energy) [J]
NX = 7

STATE_NAMES = ("alpha_t", "omega_e", "omega_clutch", "omega_v")
STATE_UNITS = ("rad", "rad/s", "rad/s", "rad/s")

# the linear system of eqs. 42-45 (clutch Close): x = (alpha_t, omega_e, omega_v)
SS_STATES = ("alpha_t", "omega_e", "omega_v")
SS_INPUTS = ("T_e_minus_T_offset", "T_load_road")   # T_e - T_offset; T_slope + T_air + T_brake
SS_OUTPUTS = ("omega_e", "omega_v")

ABSENT = -1     # value of the FSM columns H_m does not have (springs, suspension, backlash, tire)
G_CLUTCH = 0    # the only guard slot: the clutch FSM (Fig. 8)
NG = 1
