"""The data layout shared by :mod:`piezohyd_gym.envs.compiled.stepper` and its kernels
(:mod:`piezohyd_gym.envs.compiled.kernels`): rows of the kernel's outputs and the slots of
its constant vectors (numba freezes these module globals into the kernels)."""

from __future__ import annotations

from piezohyd_gym.envs.config import AMBIENT_SCALE_PA, DISPLACEMENT_SCALE_M, PRESSURE_SCALE_PA, VIOLATIONS

#: float read-outs of a step, rows of FusedStepper's (len, N) output (info keys)
FLOAT_KEYS = ("tracking_error", "voltage", "opening", "target", "displacement")
#: bool outputs, rows of the (len, N) flag output: three clippings, obs clipping, limits, ends
BOOL_KEYS = ("action_clipped", "voltage_clipped", "slew_limited", "obs_clipped") + VIOLATIONS + (
    "terminated", "truncated")
_B_OBS = 3
_B_LIM = 4
_B_TERM = _B_LIM + len(VIOLATIONS)
_B_TRUNC = _B_TERM + 1

# env constant vector layout (float64) and integer layout
(E_DVMAX, E_SLEW, E_VMIN, E_VMAX, E_K4J, E_X2LIM, E_ATM, E_MINABS, E_MAXP, E_X1LIM,
 E_EFFORT, E_INVVS, E_DT, N_E) = range(14)
(I_NV, I_NPV, I_STRIDE, I_MAXSTEPS, I_OBSAMB, I_CLAMPED, I_T, I_KIN, I_FERRO, I_METHOD, I_SUB,
 N_I) = range(12)
#: the reward's row in the kernel's float output (after the FLOAT_KEYS read-outs)
R_REWARD = 5

INV_DS = 1.0 / DISPLACEMENT_SCALE_M
INV_PS = 1.0 / PRESSURE_SCALE_PA
INV_AS = 1.0 / AMBIENT_SCALE_PA
