"""The trial's 1 kHz loop: the ticks compiled, MuJoCo stepped from compiled code, the phase
machine, perception and the person in Python only when they have something to do.

`run_ticks` (numba) runs tick after tick: `robot_tick` (called through `robot_tick_table` with one
table of the tick's arrays, `TickArrays`) checks the food's welds, reads the sensors, runs the
controller between phase-machine turns (controller.compiled.control_step), writes `ctrl` and the
tick's row of the log; then MuJoCo's C `mj_step` (by address; MjData's fields at the offsets
sim.mj_layout checks against the bindings) and the contact meter. It returns to Python when
Python has a turn: `WAKE` when the phase machine must run (its wake time,
FeedingController.next_wake_s, a capture in flight, a confirmation, the e-stop, a force past the
safety limit or, waiting for the bite, past the bite threshold), the person's turn (every
`FeedingSim.person_every_ticks` ticks), a weld event, the F/T noise running low, the end. The
viewers' transforms (the poses of named bodies every few ticks) are recorded by the kernel too.
After `FeedingController.decide` (the plain-Python phase machine) the compiled tick commands from
its state; a stop's hold command comes from Python (`apply_command`). The result is the same as
calling `controller.step` and `robot.step` every tick (tests/test_closed_loop.py holds the two to
each other).
"""

from __future__ import annotations

from typing import Callable

import mujoco
import numpy as np
from llvmlite import ir
from numba import carray, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from bitelab_data.jit import JIT
import controller.compiled as control_kernels
from controller.compiled import WAKE, control_step
from controller.feeding_controller import NULL_SPACE_REFRESH_TICKS, FeedingController
from controller.types import AbortCause, Phase
from sim.kernels import (BW_BOTH_TEETH, BW_CLOSING, BW_LOWER_TEETH, BW_UPPER_TEETH, INDEX_LAYOUT, SIM_LAYOUT, actuate,
                         check_welds, contact_totals, person_percept, read_sensors, watch_food_teeth)
from sim.mj_layout import checked_offsets, mj_step_address
from sim.experience import AFTER_STOP_WINDOW_DELAY_S
from sim.world import FeedingSim
from study.log.writer import STATE_COLUMNS, BodyPoses, StateBuffer
from study.trial.robot import SimRobot


STOPPED = (Phase.SAFETY_STOP, Phase.ESTOP)  # held by FeedingController.hold_command
WELD_EVENT = 2  # robot_tick's return bit: check_welds left an event in the sim's arrays
NOISE_LOW = 4  # ... the pre-drawn F/T noise is about to run out

_Q, _DQ, _QW = SIM_LAYOUT["q_arm_rad"][0], SIM_LAYOUT["dq_arm_rad_s"][0], SIM_LAYOUT["q_wrist_rad"][0]
_T, _J, _V = SIM_LAYOUT["T_world_fork"][0], SIM_LAYOUT["J_world_fork_arm"][0], SIM_LAYOUT["v_world_fork"][0]
_FT, _RFT, _QUAT = SIM_LAYOUT["ft_reading"][0], SIM_LAYOUT["R_world_ft"][0], SIM_LAYOUT["quat_world_fork"][0]
_BROKEN, _WELD = SIM_LAYOUT["food_broken"][0], SIM_LAYOUT["weld_events"][0]
_I_EQF, _I_EQJ = INDEX_LAYOUT["eq_fork_food"][0], INDEX_LAYOUT["eq_jaw_food"][0]
_C = {name: start for name, (start, _) in STATE_COLUMNS.items()}
_TD = control_kernels.CONTROL_LAYOUT["T_desired"][0]
_QD = control_kernels.CONTROL_LAYOUT["quat_desired_wxyz"][0]
_WEXT = control_kernels.CONTROL_LAYOUT["wrench_ext_world"][0]
_KP, _KI = control_kernels.CONTROL_LAYOUT["kP"][0], control_kernels.CONTROL_LAYOUT["kI"][0]
_TAU, _QWT = control_kernels.CONTROL_LAYOUT["tau_Nm"][0], control_kernels.CONTROL_LAYOUT["q_wrist_target"][0]
_BIAS = control_kernels.CONTROL_LAYOUT["ft_bias"][0]
_MASS = control_kernels.CONTROL_LAYOUT["scalars"][0] + control_kernels.S_MASS
# record_index: the ground truth a row logs
R_MOUTH_SITE, R_HEAD_BODY, R_FOOD_BODY, R_JAW_QADR = range(4)
_C_T, _C_PHASE, _C_Q, _C_DQ, _C_QW, _C_QWT = _C["t_s"], _C["phase"], _C["q_rad"], _C["dq_rad_s"], _C["q_wrist_rad"], _C["q_wrist_target_rad"]
_C_TAU, _C_PF, _C_QF, _C_PFD, _C_QFD = _C["tau_Nm"], _C["p_fork_m"], _C["quat_fork_wxyz"], _C["p_fork_desired_m"], _C["quat_fork_desired_wxyz"]
_C_WEXT, _C_FT, _C_KP, _C_KI = _C["wrench_ext_world"], _C["ft_raw"], _C["kP"], _C["kI_Hz"]
_C_PM, _C_QM, _C_JAW, _C_PFOOD, _C_QFOOD = _C["p_mouth_m"], _C["quat_mouth_wxyz"], _C["jaw_rad"], _C["p_food_m"], _C["quat_food_wxyz"]
_C_ON_FORK, _C_IN_TEETH = _C["food_on_fork"], _C["food_in_teeth"]
_C_BIAS, _C_MASS = _C["ft_bias"], _C["payload_mass_kg"]


@njit(**JIT)
def record_row(row, t_s, phase, tau_Nm, q_wrist_target, sim_arrays, sim_index, ctl, site_xpos, xpos, xquat, qpos,
               eq_active, record_index) -> None:
    """One tick of the log (STATE_FIELDS) into `row`, as full-precision float64."""
    row[_C_T] = t_s
    row[_C_PHASE] = phase
    for i in range(7):
        row[_C_Q + i] = sim_arrays[_Q + i]
        row[_C_DQ + i] = sim_arrays[_DQ + i]
        row[_C_TAU + i] = tau_Nm[i]
    for i in range(2):
        row[_C_QW + i] = sim_arrays[_QW + i]
        row[_C_QWT + i] = q_wrist_target[i]
    mouth, head, food = record_index[R_MOUTH_SITE], record_index[R_HEAD_BODY], record_index[R_FOOD_BODY]
    for i in range(3):
        row[_C_PF + i] = sim_arrays[_T + 4 * i + 3]
        row[_C_PFD + i] = ctl[_TD + 4 * i + 3]
        row[_C_KP + i] = ctl[_KP + i]
        row[_C_KI + i] = ctl[_KI + i]
        row[_C_PM + i] = site_xpos[mouth, i]
        row[_C_PFOOD + i] = xpos[food, i]
    for i in range(4):
        row[_C_QF + i] = sim_arrays[_QUAT + i]
        row[_C_QFD + i] = ctl[_QD + i]
        row[_C_QM + i] = xquat[head, i]
        row[_C_QFOOD + i] = xquat[food, i]
    for i in range(6):
        row[_C_WEXT + i] = ctl[_WEXT + i]
        row[_C_FT + i] = sim_arrays[_FT + i]
        row[_C_BIAS + i] = ctl[_BIAS + i]
    row[_C_MASS] = ctl[_MASS]
    row[_C_JAW] = qpos[record_index[R_JAW_QADR]]
    row[_C_ON_FORK] = 1.0 if eq_active[sim_index[_I_EQF]] and sim_arrays[_BROKEN] == 0.0 else 0.0
    row[_C_IN_TEETH] = 1.0 if eq_active[sim_index[_I_EQJ]] else 0.0


@njit(**JIT)
def robot_tick(t_s, force_wake, after_step, qpos, qvel, site_xpos, site_xmat, xanchor, xaxis, xpos, xmat, xquat,
               sensordata, ctrl, eq_active, efc_force, sim_index, sim_arrays, noise, noise_pos, ctl, traj, rows, n,
               phase, record_index, may_wake) -> int:
    """The robot's side of one tick after a physics step (see the module docstring). Returns a
    bit set: WAKE (the phase machine must run; nothing was commanded or recorded), WELD_EVENT, NOISE_LOW.

    With after_step False it neither checks the welds nor reads the sensors (the readings are
    current: the reset's, or this tick's after the phase machine's turn); with may_wake False it
    commands and records whatever the wake conditions say."""
    status = 0
    if after_step:  # (before the first step, the readings are those of the reset)
        check_welds(efc_force, eq_active, xmat, sim_index, sim_arrays)
        if sim_arrays[_WELD] != 0.0 or sim_arrays[_WELD + 2] != 0.0:
            status |= WELD_EVENT
        k = noise_pos[0]
        read_sensors(qpos, qvel, site_xpos, site_xmat, xanchor, xaxis, sensordata, sim_index, noise[k], sim_arrays)
        noise_pos[0] = k + 1
        if k + 2 >= noise.shape[0]:
            status |= NOISE_LOW
    if force_wake:  # (the phase machine estimates this tick's wrench itself)
        return status | WAKE
    if control_step(ctl, t_s, sim_arrays[_Q:_Q + 7], sim_arrays[_DQ:_DQ + 7], sim_arrays[_T:_T + 16].reshape((4, 4)),
                    sim_arrays[_J:_J + 42].reshape((6, 7)), sim_arrays[_V:_V + 6], sim_arrays[_FT:_FT + 6],
                    sim_arrays[_RFT:_RFT + 9].reshape((3, 3)), traj, NULL_SPACE_REFRESH_TICKS, may_wake) == WAKE:
        return status | WAKE
    tau, q_wrist_target = ctl[_TAU:_TAU + 7], ctl[_QWT:_QWT + 2]
    actuate(tau, q_wrist_target, sim_index, ctrl, sim_arrays)
    record_row(rows[n], t_s, phase, tau, q_wrist_target, sim_arrays, sim_index, ctl, site_xpos, xpos, xquat, qpos,
               eq_active, record_index)
    return status


@njit(**JIT)
def apply_command(t_s, tau_Nm, q_wrist_target, ctrl, sim_index, sim_arrays, ctl, row, phase, site_xpos, xpos, xquat,
                  qpos, eq_active, record_index) -> None:
    """A command the Python controller decided (a WAKE tick): actuate and record the tick."""
    actuate(tau_Nm, q_wrist_target, sim_index, ctrl, sim_arrays)
    record_row(row, t_s, phase, tau_Nm, q_wrist_target, sim_arrays, sim_index, ctl, site_xpos, xpos, xquat, qpos,
               eq_active, record_index)


# ------------------------------------------------------------------ one argument for the tick's arrays
# Handing numba ~25 arrays costs more than the tick's math (~60 ns each to type-check), so the loop
# passes one table of (address, rows, columns) instead; `TickArrays` keeps the arrays alive and the
# kernel views them again with `carray`. The MjData arrays keep their addresses for the MjData's life.
SLOTS = ("qpos", "qvel", "site_xpos", "site_xmat", "xanchor", "xaxis", "xpos", "xmat", "xquat", "sensordata", "ctrl",
         "eq_active", "sim_index", "sim_arrays", "noise", "noise_pos", "ctl", "traj", "rows", "record_index",
         "contact_is_robot", "contact_group", "contact_totals", "contact_peak", "contact_impulse", "contact_current",
         "contact_window_peak", "teeth_of_geom", "bite_watch", "tf_t", "tf_p", "tf_q", "tf_body", "percept")
(S_QPOS, S_QVEL, S_SITE_XPOS, S_SITE_XMAT, S_XANCHOR, S_XAXIS, S_XPOS, S_XMAT, S_XQUAT, S_SENSORDATA, S_CTRL,
 S_EQ_ACTIVE, S_SIM_INDEX, S_SIM_ARRAYS, S_NOISE, S_NOISE_POS, S_CTL, S_TRAJ, S_ROWS, S_RECORD_INDEX,
 S_CONTACT_IS_ROBOT, S_CONTACT_GROUP, S_CONTACT_TOTALS, S_CONTACT_PEAK, S_CONTACT_IMPULSE, S_CONTACT_CURRENT,
 S_CONTACT_WINDOW_PEAK, S_TEETH_OF_GEOM, S_BITE_WATCH, S_TF_T, S_TF_P, S_TF_Q, S_TF_BODY, S_PERCEPT) = range(len(SLOTS))


class TickArrays:
    """The arrays of a trial's ticks as one int64 table (address, rows, columns) per SLOTS entry."""

    def __init__(self, **arrays: np.ndarray):
        self.table = np.zeros((len(SLOTS), 3), dtype=np.int64)
        self._arrays: dict[str, np.ndarray] = {}
        for name in SLOTS:
            self.set(name, arrays[name])

    def get(self, name: str) -> np.ndarray:
        """The array slot `name` points at."""
        return self._arrays[name]

    def set(self, name: str, array: np.ndarray) -> None:
        """Point slot `name` at `array` (C-contiguous, of the dtype the slot is read as)."""
        if not array.flags.c_contiguous:
            raise ValueError(f"{name}: the tick's arrays must be C-contiguous")
        self._arrays[name] = array  # keeps it alive while the table points at it
        rows, cols = (array.shape + (0,))[:2] if array.ndim <= 2 else (None, None)
        self.table[SLOTS.index(name)] = (array.ctypes.data, rows, cols)


@intrinsic
def _pointer(typingctx, address):
    """An int64 address as a void pointer (for carray)."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)
    return types.voidptr(types.int64), codegen


# (signatures given: else a version for each slot number, a literal at every call)
@njit(types.float64[::1](types.int64[:, ::1], types.int64), **JIT)
def _f1(table, slot):
    return carray(_pointer(table[slot, 0]), (table[slot, 1],), np.float64)


@njit(types.float64[:, ::1](types.int64[:, ::1], types.int64), **JIT)
def _f2(table, slot):
    return carray(_pointer(table[slot, 0]), (table[slot, 1], table[slot, 2]), np.float64)


@njit(types.int64[::1](types.int64[:, ::1], types.int64), **JIT)
def _i1(table, slot):
    return carray(_pointer(table[slot, 0]), (table[slot, 1],), np.int64)


@njit(types.boolean[::1](types.int64[:, ::1], types.int64), **JIT)
def _b1(table, slot):
    return carray(_pointer(table[slot, 0]), (table[slot, 1],), np.bool_)


# One signature for every caller (run_ticks' two calls and Python's after a wake): left to itself numba
# compiles a version per call site's literal arguments, three copies of the whole tick (~7 s of compile).
@njit(types.int64(types.float64, types.boolean, types.boolean, types.int64[:, ::1], types.float64[::1], types.int64,
                  types.int64, types.boolean), **JIT)
def robot_tick_table(t_s, force_wake, after_step, table, efc_force, n, phase, may_wake) -> int:
    """robot_tick on the arrays of a TickArrays table."""
    eq_active = _b1(table, S_EQ_ACTIVE)
    return robot_tick(t_s, force_wake, after_step, _f1(table, S_QPOS), _f1(table, S_QVEL), _f2(table, S_SITE_XPOS),
                      _f2(table, S_SITE_XMAT), _f2(table, S_XANCHOR), _f2(table, S_XAXIS), _f2(table, S_XPOS),
                      _f2(table, S_XMAT), _f2(table, S_XQUAT), _f1(table, S_SENSORDATA), _f1(table, S_CTRL), eq_active,
                      efc_force, _i1(table, S_SIM_INDEX), _f1(table, S_SIM_ARRAYS), _f2(table, S_NOISE),
                      _i1(table, S_NOISE_POS), _f1(table, S_CTL), _f2(table, S_TRAJ), _f2(table, S_ROWS), n, phase,
                      _i1(table, S_RECORD_INDEX), may_wake)


# ------------------------------------------------------------------ the ticks between Python's turns
# run_ticks steps MuJoCo itself (its C mj_step, by address) and reads MjData's fields at the byte
# offsets sim.mj_layout checked against the bindings. A tick goes through four stages; the kernel
# returns to Python, with the stage to resume at, where Python has a turn.
STAGE_TICK, STAGE_COMMANDED, STAGE_PERSON, STAGE_STEP = range(4)
END, PERSON = 8, 32  # run_ticks' return bits, beside WAKE, WELD_EVENT and NOISE_LOW
# loop: the loop's state between calls (int64)
L_STAGE, L_N, L_TICK, L_PERSON_TICK, L_PHASE, L_ENDED, L_AFTER_STEP, L_TF_N = range(8)
# mj: the addresses and offsets run_ticks steps and reads MuJoCo with (int64)
(M_STEP, M_MODEL, M_DATA, M_TIME, M_NCON, M_NEFC, M_CONTACT, M_EFC_FORCE, M_CONTACT_WORDS, M_GEOM_COL,
 M_EFC_COL) = range(11)


@intrinsic
def _call_mj_step(typingctx, fn, model, data):
    """fn(model, data) for C's void mj_step(const mjModel*, mjData*), all three given as addresses."""
    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [cgutils.voidptr_t, cgutils.voidptr_t])
        step = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(step, [builder.inttoptr(args[1], cgutils.voidptr_t), builder.inttoptr(args[2], cgutils.voidptr_t)])
        return context.get_dummy_value()
    return types.void(types.int64, types.int64, types.int64), codegen


@njit(**JIT)
def _field(mj, slot, dtype):
    return carray(_pointer(mj[M_DATA] + mj[slot]), (1,), dtype)[0]


@njit(**JIT)
def record_poses(t_s, xpos, xquat, bodies, i, t_out, p_out, q_out) -> None:
    """Row i of the viewers' transforms: t_s, and each body's world position and quaternion."""
    t_out[i] = t_s
    for k in range(bodies.shape[0]):
        for j in range(3):
            p_out[i, 3 * k + j] = xpos[bodies[k], j]
        for j in range(4):
            q_out[i, 4 * k + j] = xquat[bodies[k], j]


@njit(**JIT)
def run_ticks(table, mj, loop, max_t_s, dt_s, force_wake, tf_every_ticks, person_every_ticks) -> int:
    """The loop's ticks (run_closed_loop's, in the same order) from loop[L_STAGE] until Python has
    a turn: a robot_tick status (WAKE, WELD_EVENT, NOISE_LOW), PERSON (the person's turn, every
    person_every_ticks, its percept gathered into the percept slot) or END (the last command has
    been stepped). Returns the bits, with loop[L_STAGE] where to resume. Every tf_every_ticks,
    before the step, the time and the tf_body bodies' xpos and xquat go into row loop[L_TF_N] of
    tf_t, tf_p (K x 3 per row) and tf_q (K x 4)."""
    while True:
        stage = loop[L_STAGE]
        if stage == STAGE_TICK:
            t = _field(mj, M_TIME, np.float64)
            efc_force = carray(_pointer(_field(mj, M_EFC_FORCE, np.int64)), (_field(mj, M_NEFC, np.int32),), np.float64)
            after_step = loop[L_AFTER_STEP] != 0
            if after_step and (loop[L_ENDED] != 0 or t >= max_t_s):
                return robot_tick_table(t, True, True, table, efc_force, loop[L_N], 0, True) | END
            loop[L_STAGE] = STAGE_COMMANDED
            status = robot_tick_table(t, force_wake, after_step, table, efc_force, loop[L_N], loop[L_PHASE], True)
            if status:
                return status
        elif stage == STAGE_COMMANDED:
            loop[L_N] += 1
            loop[L_STAGE] = STAGE_PERSON
            if loop[L_TICK] % tf_every_ticks == 0 and loop[L_TF_N] < table[S_TF_T, 1]:
                record_poses(_field(mj, M_TIME, np.float64), _f2(table, S_XPOS), _f2(table, S_XQUAT),
                             _i1(table, S_TF_BODY), loop[L_TF_N], _f1(table, S_TF_T), _f2(table, S_TF_P),
                             _f2(table, S_TF_Q))
                loop[L_TF_N] += 1
        elif stage == STAGE_PERSON:
            due = loop[L_PERSON_TICK] % person_every_ticks == 0 or _i1(table, S_BITE_WATCH)[BW_BOTH_TEETH] != 0
            loop[L_PERSON_TICK] += 1
            loop[L_STAGE] = STAGE_STEP
            if due:  # (the person's percept gathered here: one call fewer from Python a turn)
                person_percept(_field(mj, M_TIME, np.float64), _f2(table, S_SITE_XPOS), _f2(table, S_SITE_XMAT),
                               _f2(table, S_XPOS), _f2(table, S_XMAT), _f1(table, S_QPOS), _b1(table, S_EQ_ACTIVE),
                               _i1(table, S_SIM_INDEX), _f1(table, S_SIM_ARRAYS), _i1(table, S_BITE_WATCH),
                               _f1(table, S_CONTACT_CURRENT), _f1(table, S_PERCEPT))
                return PERSON
        else:
            _call_mj_step(mj[M_STEP], mj[M_MODEL], mj[M_DATA])
            ncon = _field(mj, M_NCON, np.int32)
            current = _f1(table, S_CONTACT_CURRENT)
            current[0] = 0.0  # (what the person feels this tick: nothing, unless a contact says otherwise)
            watch = _i1(table, S_BITE_WATCH)  # (as FeedingSim.after_physics: the grip at the step, not the next turn)
            watch[BW_UPPER_TEETH] = watch[BW_LOWER_TEETH] = 0
            if watch[BW_CLOSING] != 0:
                watch[BW_BOTH_TEETH] = 0
            if ncon:
                words = carray(_pointer(_field(mj, M_CONTACT, np.int64)), (ncon, mj[M_CONTACT_WORDS]), np.int32)
                efc_force = carray(_pointer(_field(mj, M_EFC_FORCE, np.int64)), (_field(mj, M_NEFC, np.int32),),
                                   np.float64)
                current[0] = contact_totals(
                    words, mj[M_GEOM_COL], mj[M_EFC_COL], efc_force,
                    _b1(table, S_CONTACT_IS_ROBOT),
                    _i1(table, S_CONTACT_GROUP), _f1(table, S_CONTACT_TOTALS), _f1(table, S_CONTACT_PEAK),
                    _f1(table, S_CONTACT_WINDOW_PEAK), _f1(table, S_CONTACT_IMPULSE), dt_s)
                watch_food_teeth(words, mj[M_GEOM_COL], mj[M_EFC_COL], efc_force, _i1(table, S_TEETH_OF_GEOM), watch,
                                 _b1(table, S_EQ_ACTIVE), _i1(table, S_SIM_INDEX), _f1(table, S_SIM_ARRAYS))
            loop[L_AFTER_STEP] = 1
            loop[L_TICK] += 1
            loop[L_STAGE] = STAGE_TICK


def mujoco_access(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """run_ticks' `mj` table for this model and data."""
    offsets = checked_offsets()
    mj = np.zeros(11, dtype=np.int64)
    mj[[M_STEP, M_MODEL, M_DATA]] = mj_step_address(), model._address, data._address
    mj[[M_TIME, M_NCON, M_NEFC, M_CONTACT, M_EFC_FORCE]] = [offsets[f] for f in ("time", "ncon", "nefc", "contact",
                                                                                  "efc_force")]
    mj[[M_CONTACT_WORDS, M_GEOM_COL, M_EFC_COL]] = [offsets["contact_size"] // 4, offsets["contact.geom"] // 4,
                                                    offsets["contact.efc_address"] // 4]
    return mj


def run_closed_loop(sim: FeedingSim, robot: SimRobot, controller: FeedingController, buf: StateBuffer, *,
                    confirm: Callable[[str], bool], max_t_s: float, phase_index: dict[str, int],
                    tf_bodies: tuple[str, ...], tf_every_ticks: int) -> BodyPoses:
    """Run the trial from the robot's reset state until the controller ends it (or max_t_s):
    `confirm(kind)` answers the proctor's confirmations. The ticks' rows go to `buf`; returns the
    world poses of the bodies `tf_bodies` every `tf_every_ticks` ticks, before the step (for viewers)."""
    m, d = sim.model, sim.data
    qpos, site_xpos, xpos, xquat, ctrl, eq_active = d.qpos, d.site_xpos, d.xpos, d.xquat, d.ctrl, d.eq_active
    index, arrays, ctl = sim.index, sim.arrays, controller.arrays.buffer
    ids = sim.ids
    record_index = np.array([ids.mouth_site, ids.head_body, ids.food_body, ids.jaw_qadr], dtype=np.int64)
    buf.reserve(buf.n + int(max_t_s / m.opt.timestep) + 2)
    rows = buf.rows
    meter = sim.contacts
    tick_arrays = TickArrays(
        qpos=qpos, qvel=d.qvel, site_xpos=site_xpos, site_xmat=d.site_xmat, xanchor=d.xanchor, xaxis=d.xaxis,
        xpos=xpos, xmat=d.xmat, xquat=xquat, sensordata=d.sensordata, ctrl=ctrl, eq_active=eq_active, sim_index=index,
        sim_arrays=arrays, noise=sim.noise_block(), noise_pos=sim.noise_pos, ctl=ctl, traj=controller.trajectory_packed,
        rows=rows, record_index=record_index, contact_is_robot=meter.is_robot, contact_group=meter.group_of,
        contact_totals=meter.totals_N, contact_peak=meter.peak_N, contact_impulse=meter.impulse_Ns,
        contact_current=meter.current, contact_window_peak=meter.window_peak_N, teeth_of_geom=sim.teeth_of_geom,
        bite_watch=sim.bite_watch, percept=sim.percept,
        **_pose_arrays(m, tf_bodies, int(max_t_s / m.opt.timestep) // tf_every_ticks + 2))
    table, mj = tick_arrays.table, mujoco_access(m, d)
    loop = np.zeros(8, dtype=np.int64)
    loop[[L_N, L_PERSON_TICK, L_PHASE, L_ENDED]] = (buf.n, sim.ticks_since_reset, phase_index[controller.phase.value],
                                                    controller.finished(d.time))
    confirmed: dict[str, bool] = {}
    n_plans = len(controller.planned)
    last_request: str | None = None
    force = False
    window_from: float | None = None
    dt_s, person_every = m.opt.timestep, sim.person_every_ticks
    try:
        while True:
            status = run_ticks(table, mj, loop, max_t_s, dt_s, force or robot.estop, tf_every_ticks, person_every)
            if status & WELD_EVENT:
                sim.record_weld_events()
            if status & END:
                break
            if status & NOISE_LOW:
                tick_arrays.set("noise", sim.noise_block(grow=True))
            if status & PERSON:
                sim.respond_to_percept()
            if status & WAKE:
                t, n = d.time, int(loop[L_N])
                state = robot.observe(sim.current_sensors(), last_request)
                pending = controller.awaiting_confirmation
                if pending is not None:
                    if pending not in confirmed:
                        confirmed[pending] = confirm(pending)
                        if not confirmed[pending]:
                            controller.abort(AbortCause.PROCTOR_DECLINED, t, stage=pending)
                            break
                    state.confirmed = confirmed[pending]
                was_stopped = controller.phase in STOPPED
                last_request = controller.decide(state)
                phase = loop[L_PHASE] = phase_index[controller.phase.value]
                loop[L_ENDED] = controller.finished(t)
                if len(controller.planned) != n_plans:
                    n_plans = len(controller.planned)
                    tick_arrays.set("traj", controller.trajectory_packed)
                if controller.phase in STOPPED:
                    if not was_stopped:
                        window_from = t + AFTER_STOP_WINDOW_DELAY_S
                    if window_from is not None and t >= window_from:
                        meter.start_window()  # what the person feels once the impact that stopped the arm is over
                        window_from = None
                    command = controller.hold_command(state)
                    apply_command(t, np.asarray(command.tau_Nm, dtype=float), np.asarray(command.q_wrist_target_rad, dtype=float),
                                  ctrl, index, arrays, ctl, rows[n], phase, site_xpos, xpos, xquat, qpos, eq_active,
                                  record_index)
                else:  # the phase machine has had its turn: the compiled tick commands and records
                    robot_tick_table(t, False, False, table, d.efc_force, n, phase, False)
                # (stopped, Python commands every tick: the safe stop's retraction)
                force = last_request is not None or robot.pending_capture is not None or controller.phase in STOPPED
    finally:
        buf.n = int(loop[L_N])
        sim.ticks_since_reset = int(loop[L_PERSON_TICK])
    n_tf, k = int(loop[L_TF_N]), len(tf_bodies)
    return BodyPoses(tuple(tf_bodies), tick_arrays.get("tf_t")[:n_tf].copy(),
                     tick_arrays.get("tf_p")[:n_tf].reshape(n_tf, k, 3).copy(),
                     tick_arrays.get("tf_q")[:n_tf].reshape(n_tf, k, 4).copy())


def _pose_arrays(model: mujoco.MjModel, names: tuple[str, ...], capacity: int) -> dict[str, np.ndarray]:
    """run_ticks' arrays for the viewers' transforms of the bodies `names`, room for `capacity` rows."""
    k = len(names)
    return dict(tf_t=np.zeros(capacity), tf_p=np.zeros((capacity, 3 * k)), tf_q=np.zeros((capacity, 4 * k)),
                tf_body=np.array([model.body(name).id for name in names], dtype=np.int64))
