"""The data layout shared by :mod:`piezohyd_gym.envs.compiled.stepper` and its kernels
(:mod:`piezohyd_gym.envs.compiled.kernels`): the rows of the kernel's outputs (:class:`Out`,
:class:`Flag`) and the slots of its constant vectors (:class:`EF`, :class:`EI`).  numba
freezes these module globals into the kernels; every length is derived from the names."""

from __future__ import annotations

from enum import IntEnum, unique

from piezohyd_gym.envs.config import AMBIENT_SCALE_PA, DISPLACEMENT_SCALE_M, PRESSURE_SCALE_PA, VIOLATIONS
from piezohyd_gym.physics import choices as ch

# the output maps the kernel implements (choices.VALVE_OUTPUT's codes, as physics/compiled/layout.py's IMPLEMENTED)
_OUTPUTS = ("geometric", "flow_area", "mass_flow")
if set(ch.VALVE_OUTPUT.values) != set(_OUTPUTS):  # pragma: no cover
    raise ImportError(
        f"the fused env kernel implements valve_output = {_OUTPUTS}, the table has {ch.VALVE_OUTPUT.values}"
    )
OUT_GEOMETRIC = ch.VALVE_OUTPUT.code("geometric")
OUT_FLOW_AREA = ch.VALVE_OUTPUT.code("flow_area")
OUT_MASS_FLOW = ch.VALVE_OUTPUT.code("mass_flow")


def _contiguous(cls):
    """Check that an IntEnum's members are 0, 1, ..., len - 1 (no alias, no hole)."""
    unique(cls)
    if [int(m) for m in cls] != list(range(len(cls))):  # pragma: no cover
        raise ImportError(f"{cls.__name__}: the slots must be numbered 0 .. {len(cls) - 1} in order")
    return cls


@_contiguous
class Out(IntEnum):
    """Rows of the kernel's float output (len(Out), N): the read-outs (info keys, lower case) and the reward."""

    TRACKING_ERROR = 0
    VOLTAGE = 1
    OPENING = 2
    TARGET = 3
    DISPLACEMENT = 4
    REWARD = 5


#: float read-outs of a step, the rows of Out before the reward (info keys)
FLOAT_KEYS = tuple(m.name.lower() for m in Out if m is not Out.REWARD)


@_contiguous
class Flag(IntEnum):
    """Rows of the kernel's bool output (len(Flag), N): three clippings, obs clipping, the
    limit violations (:data:`~piezohyd_gym.envs.config.VIOLATIONS`, in order), the episode ends."""

    ACTION_CLIPPED = 0
    VOLTAGE_CLIPPED = 1
    SLEW_LIMITED = 2
    OBS_CLIPPED = 3
    OVER_STRETCH = 4
    CAVITATION = 5
    OVER_PRESSURE = 6
    PISTON_TRAVEL = 7
    NON_FINITE = 8
    TERMINATED = 9
    TRUNCATED = 10


#: bool outputs, the rows of Flag (info keys and the episode ends)
BOOL_KEYS = tuple(m.name.lower() for m in Flag)
#: the violations' rows of Flag: Flag.OVER_STRETCH .. Flag.NON_FINITE
LIMITS = slice(Flag.OVER_STRETCH, Flag.NON_FINITE + 1)
if BOOL_KEYS[LIMITS] != VIOLATIONS:  # pragma: no cover
    raise ImportError(
        f"envs.compiled.layout.Flag has the limits {BOOL_KEYS[LIMITS]}, config.VIOLATIONS is {VIOLATIONS}"
    )


@_contiguous
class EF(IntEnum):
    """Slots of the env's float constant vector ``e``."""

    DVMAX = 0  # voltage increment of the action 1
    SLEW = 1  # slew limit per step
    VMIN = 2  # voltage range
    VMAX = 3
    K4J = 4  # 4 / jet diameter (valve.valve_opening's factor)
    X2LIM = 5  # displacement of the stretch limit
    ATM = 6  # atmospheric pressure
    MINABS = 7  # lowest absolute chamber pressure
    MAXP = 8  # highest chamber pressure
    X1LIM = 9  # piston travel limit
    EFFORT = 10  # effort weight of the reward
    INVVS = 11  # 1 / voltage scale of the observation
    DT = 12  # control step


@_contiguous
class EI(IntEnum):
    """Slots of the env's integer constant vector ``ie``."""

    NV = 0  # past voltages in the observation
    NPV = 1  # preview samples
    STRIDE = 2  # preview stride
    MAXSTEPS = 3  # episode length
    OBSAMB = 4  # observe the ambient pressure (0/1)
    CLAMPED = 5  # clamped-cavity kinematics (0/1: |x2| against the stretch limit)
    T = 6  # target samples per row
    KIN = 7  # the physics' codes: kinematics, stack model, integrator, substeps
    FERRO = 8
    METHOD = 9
    SUB = 10
    OUTPUT = 11  # the tracked output map (choices.VALVE_OUTPUT's code)


@_contiguous
class Op(IntEnum):
    """Rows of the per-episode operating-point array ``op4`` (len(Op), N)."""

    AMBIENT = 0  # ambient pressure
    REST = 1  # rest pressure
    X2_REST = 2  # x2 at rest
    SEAT_GAP = 3  # the seat gap (valve.valve_opening's, per row)
    # the mass-flow map's per-row constants (valve.flow_constants; zeros for the other maps)
    FLOW_Q = 4  # 1 - (p_down / p_up)^(1/7)
    FLOW_B7 = 5  # (p_down / p_up)^(1/7)
    FLOW_PCQ = 6  # PSI2_CRIT / q
    FLOW_REV = 7  # 1.0: reversed flow (supply below the exit pressure)
    FLOW_YREF = 8  # Y at o = 1


N_E = len(EF)
N_I = len(EI)

INV_DS = 1.0 / DISPLACEMENT_SCALE_M
INV_PS = 1.0 / PRESSURE_SCALE_PA
INV_AS = 1.0 / AMBIENT_SCALE_PA
