"""The simulated robot's side of a 1 kHz tick, compiled with numba: sensor reading (joint state,
fork pose and Jacobian, F/T with bias and noise), actuation (torque limits, the servos' speed
profile), the welds that hold the food, and the contact meter's sums.

All functions take MjData's own arrays (views that stay valid for the life of the MjData) and
`FeedingSim`'s preallocated arrays, so a tick allocates nothing and crosses into Python once.
Compiled with `cache=True` and no `fastmath` (same seed, same bytes).

`SIM_LAYOUT` names the slices of the sim's float64 work array (`FeedingSim.arrays`), `INDEX_LAYOUT`
those of its int64 index array (`FeedingSim.index`): ids and addresses, looked up once by name.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bitelab_data.jit import JIT


def _offsets(layout: tuple[tuple[str, int], ...]) -> dict[str, tuple[int, int]]:
    """{name: (start, stop)} of consecutive slices of the given sizes."""
    out, start = {}, 0
    for name, size in layout:
        out[name], start = (start, start + size), start + size
    return out


SIM_LAYOUT = _offsets((
    # this tick's readings (what a robot driver reports)
    ("q_arm_rad", 7), ("dq_arm_rad_s", 7), ("q_wrist_rad", 2), ("T_world_fork", 16), ("J_world_fork_arm", 42),
    ("v_world_fork", 6), ("ft_reading", 6), ("R_world_ft", 9), ("p_world_ft_m", 3), ("quat_world_fork", 4),
    # the trial's sensor and actuator constants, and the servos' moving set point
    ("ft_bias", 6), ("ft_noise_std", 6), ("ft_counts_per_unit", 6), ("torque_limit_Nm", 7), ("servo_setpoint_rad", 2), ("servo_max_step_rad", 1),
    # the food's hold: retention, lateral factor, fragile (0/1), break force, the bite's grip; outputs
    ("retention_N", 1), ("lateral_factor", 1), ("fragile", 1), ("break_force_N", 1), ("grip_N", 1),
    ("pull_off_force_N", 1), ("food_broken", 1), ("weld_events", 4), ("pull_off_sum_N", 1),
    # what the person's percept is made from: the food's half extents, the fork tip and the time at its last turn
    ("food_half_extents_m", 3), ("last_tip_world_m", 3), ("last_person_t_s", 1),
    # the largest push of the food on the incisors while the fork alone holds it (output)
    ("bite_load_N", 1),
))
SIM_SIZE = max(stop for _, stop in SIM_LAYOUT.values())
INDEX_LAYOUT = _offsets((
    ("arm_qadr", 7), ("arm_dadr", 7), ("wrist_qadr", 2), ("wrist_dadr", 2), ("jacobian_joints", 9), ("jacobian_dofs", 9),
    ("arm_act", 7), ("wrist_act", 2), ("tip_site", 1), ("ft_site", 1), ("fork_body", 1), ("eq_fork_food", 1),
    ("eq_jaw_food", 1), ("force_adr", 1), ("torque_adr", 1),
    ("mouth_site", 1), ("food_body", 1), ("food_geom_code", 1), ("jaw_qadr", 1), ("neck_qadr", 3),
))
INDEX_SIZE = max(stop for _, stop in INDEX_LAYOUT.values())

# Weld event codes in arrays["weld_events"] = [fork code, fork force N, jaw code, jaw force N]
WELD_NONE, WELD_TORE_OFF, WELD_BROKE, WELD_RELEASED, WELD_SLIPPED = 0, 1, 2, 3, 4
WELD_EVENT_KINDS = {WELD_TORE_OFF: "food_tore_off_tines", WELD_BROKE: "food_broke",
                    WELD_RELEASED: "food_released_from_fork", WELD_SLIPPED: "bite_slipped"}

_Q, _DQ, _QW = SIM_LAYOUT["q_arm_rad"][0], SIM_LAYOUT["dq_arm_rad_s"][0], SIM_LAYOUT["q_wrist_rad"][0]
_T, _J, _V = SIM_LAYOUT["T_world_fork"][0], SIM_LAYOUT["J_world_fork_arm"][0], SIM_LAYOUT["v_world_fork"][0]
_FT, _RFT, _PFT = SIM_LAYOUT["ft_reading"][0], SIM_LAYOUT["R_world_ft"][0], SIM_LAYOUT["p_world_ft_m"][0]
_QUAT, _BIAS, _STD = SIM_LAYOUT["quat_world_fork"][0], SIM_LAYOUT["ft_bias"][0], SIM_LAYOUT["ft_noise_std"][0]
_CPU = SIM_LAYOUT["ft_counts_per_unit"][0]
_TLIM, _SERVO, _SERVO_STEP = SIM_LAYOUT["torque_limit_Nm"][0], SIM_LAYOUT["servo_setpoint_rad"][0], SIM_LAYOUT["servo_max_step_rad"][0]
_RET, _LAT, _FRAG = SIM_LAYOUT["retention_N"][0], SIM_LAYOUT["lateral_factor"][0], SIM_LAYOUT["fragile"][0]
_BREAK, _GRIP, _PULL = SIM_LAYOUT["break_force_N"][0], SIM_LAYOUT["grip_N"][0], SIM_LAYOUT["pull_off_force_N"][0]
_BROKEN, _WELD = SIM_LAYOUT["food_broken"][0], SIM_LAYOUT["weld_events"][0]
_PULL_SUM, _BITE_LOAD = SIM_LAYOUT["pull_off_sum_N"][0], SIM_LAYOUT["bite_load_N"][0]
_I_ARM_Q, _I_ARM_D = INDEX_LAYOUT["arm_qadr"][0], INDEX_LAYOUT["arm_dadr"][0]
_I_WQ, _I_WD = INDEX_LAYOUT["wrist_qadr"][0], INDEX_LAYOUT["wrist_dadr"][0]
_I_JJ, _I_JD = INDEX_LAYOUT["jacobian_joints"][0], INDEX_LAYOUT["jacobian_dofs"][0]
_I_ARM_ACT, _I_WRIST_ACT = INDEX_LAYOUT["arm_act"][0], INDEX_LAYOUT["wrist_act"][0]
_I_TIP, _I_FT, _I_FORK = INDEX_LAYOUT["tip_site"][0], INDEX_LAYOUT["ft_site"][0], INDEX_LAYOUT["fork_body"][0]
_I_EQF, _I_EQJ = INDEX_LAYOUT["eq_fork_food"][0], INDEX_LAYOUT["eq_jaw_food"][0]
_I_FADR, _I_TADR = INDEX_LAYOUT["force_adr"][0], INDEX_LAYOUT["torque_adr"][0]


@njit(**JIT)
def mat2quat(mat: np.ndarray, quat: np.ndarray) -> None:
    """mujoco.mju_mat2Quat: rotation matrix (9,) row-major -> unit quaternion (4,) [w, x, y, z]."""
    if mat[0] + mat[4] + mat[8] > 0:
        quat[0] = 0.5 * math.sqrt(1.0 + mat[0] + mat[4] + mat[8])
        quat[1] = 0.25 * (mat[7] - mat[5]) / quat[0]
        quat[2] = 0.25 * (mat[2] - mat[6]) / quat[0]
        quat[3] = 0.25 * (mat[3] - mat[1]) / quat[0]
    elif mat[0] > mat[4] and mat[0] > mat[8]:
        quat[1] = 0.5 * math.sqrt(1.0 + mat[0] - mat[4] - mat[8])
        quat[0] = 0.25 * (mat[7] - mat[5]) / quat[1]
        quat[2] = 0.25 * (mat[1] + mat[3]) / quat[1]
        quat[3] = 0.25 * (mat[2] + mat[6]) / quat[1]
    elif mat[4] > mat[8]:
        quat[2] = 0.5 * math.sqrt(1.0 - mat[0] + mat[4] - mat[8])
        quat[0] = 0.25 * (mat[2] - mat[6]) / quat[2]
        quat[1] = 0.25 * (mat[1] + mat[3]) / quat[2]
        quat[3] = 0.25 * (mat[5] + mat[7]) / quat[2]
    else:
        quat[3] = 0.5 * math.sqrt(1.0 - mat[0] - mat[4] + mat[8])
        quat[0] = 0.25 * (mat[3] - mat[1]) / quat[3]
        quat[1] = 0.25 * (mat[2] + mat[6]) / quat[3]
        quat[2] = 0.25 * (mat[5] + mat[7]) / quat[3]
    norm = math.sqrt(quat[0] ** 2 + quat[1] ** 2 + quat[2] ** 2 + quat[3] ** 2)
    for i in range(4):
        quat[i] /= norm


@njit(**JIT)
def read_sensors(qpos, qvel, site_xpos, site_xmat, xanchor, xaxis, sensordata, index, noise_row, arrays) -> None:
    """Fill this tick's readings in `arrays` (SIM_LAYOUT) from MjData after a step.

    The fork-tip Jacobian is built from the hinge axes and anchors (each column [axis x (p_tip -
    anchor); axis]), which is what mj_jacSite computes for this chain of hinges. The F/T reading
    is the ATI convention (the wrench the fork side applies to the sensor) plus bias and noise,
    in whole counts (sim.ft_sensor): `noise_row` (6,) is this tick's standard-normal draw."""
    tip, ft = index[_I_TIP], index[_I_FT]
    for i in range(7):
        arrays[_Q + i] = qpos[index[_I_ARM_Q + i]]
        arrays[_DQ + i] = qvel[index[_I_ARM_D + i]]
    for i in range(2):
        arrays[_QW + i] = qpos[index[_I_WQ + i]]
    for r in range(3):
        for c in range(3):
            arrays[_T + 4 * r + c] = site_xmat[tip, 3 * r + c]
            arrays[_RFT + 3 * r + c] = site_xmat[ft, 3 * r + c]
        arrays[_T + 4 * r + 3] = site_xpos[tip, r]
        arrays[_PFT + r] = site_xpos[ft, r]
    arrays[_T + 12] = arrays[_T + 13] = arrays[_T + 14] = 0.0
    arrays[_T + 15] = 1.0
    mat2quat(site_xmat[tip], arrays[_QUAT:_QUAT + 4])
    for r in range(6):
        arrays[_V + r] = 0.0
    for c in range(9):  # 7 arm joints, then scoop and twirl
        j = index[_I_JJ + c]
        ax, ay, az = xaxis[j, 0], xaxis[j, 1], xaxis[j, 2]
        rx = site_xpos[tip, 0] - xanchor[j, 0]
        ry = site_xpos[tip, 1] - xanchor[j, 1]
        rz = site_xpos[tip, 2] - xanchor[j, 2]
        col = (ay * rz - az * ry, az * rx - ax * rz, ax * ry - ay * rx, ax, ay, az)
        qd = qvel[index[_I_JD + c]]
        for r in range(6):
            arrays[_V + r] += col[r] * qd
            if c < 7:
                arrays[_J + 7 * r + c] = col[r]
    fa, ta = index[_I_FADR], index[_I_TADR]
    for i in range(3):
        force = -sensordata[fa + i] + arrays[_BIAS + i] + noise_row[i] * arrays[_STD + i]
        torque = -sensordata[ta + i] + arrays[_BIAS + 3 + i] + noise_row[3 + i] * arrays[_STD + 3 + i]
        # (+ 0.0: a count of zero is +0, never -0, so that the value is exactly count / counts_per_unit)
        arrays[_FT + i] = (np.rint(force * arrays[_CPU + i]) + 0.0) / arrays[_CPU + i]
        arrays[_FT + 3 + i] = (np.rint(torque * arrays[_CPU + 3 + i]) + 0.0) / arrays[_CPU + 3 + i]


@njit(**JIT)
def actuate(tau_Nm, q_wrist_target_rad, index, ctrl, arrays) -> None:
    """Arm torques within their limits (on top of gravity compensation) and the servos' set points,
    which move towards the target at most at the servo's no-load speed."""
    for i in range(7):
        lim = arrays[_TLIM + i]
        ctrl[index[_I_ARM_ACT + i]] = min(max(tau_Nm[i], -lim), lim)
    step = arrays[_SERVO_STEP]
    for i in range(2):
        s = arrays[_SERVO + i]
        s = s + min(max(q_wrist_target_rad[i] - s, -step), step)
        arrays[_SERVO + i] = s
        ctrl[index[_I_WRIST_ACT + i]] = s


@njit(**JIT)
def _weld_rows_start(eq_active_at_step, eq_id) -> int:
    """First efc row of weld `eq_id`: MuJoCo puts equality rows first, six per active weld in id order."""
    start = 0
    for e in range(eq_id):
        start += 6 if eq_active_at_step[e] else 0
    return start


@njit(**JIT)
def check_welds(efc_force, eq_active, xmat, index, arrays) -> None:
    """Let go of the food where the load beats what holds it (or break a fragile food).

    Reads the welds' constraint forces of the step just taken; switches a weld off in `eq_active`
    and writes [fork code, force, jaw code, force] into arrays["weld_events"] (codes WELD_*)."""
    eq_fork, eq_jaw = index[_I_EQF], index[_I_EQJ]
    # the rows of this step's efc_force follow the welds active in it: read before switching any off
    fork_held, jaw_held = eq_active[eq_fork], eq_active[eq_jaw]
    s_fork, s_jaw = _weld_rows_start(eq_active, eq_fork), _weld_rows_start(eq_active, eq_jaw)
    for i in range(4):
        arrays[_WELD + i] = 0.0
    if fork_held:
        fork = index[_I_FORK]
        f0 = xmat[fork, 0] * efc_force[s_fork] + xmat[fork, 3] * efc_force[s_fork + 1] + xmat[fork, 6] * efc_force[s_fork + 2]
        f1 = xmat[fork, 1] * efc_force[s_fork] + xmat[fork, 4] * efc_force[s_fork + 1] + xmat[fork, 7] * efc_force[s_fork + 2]
        axial = xmat[fork, 2] * efc_force[s_fork] + xmat[fork, 5] * efc_force[s_fork + 1] + xmat[fork, 8] * efc_force[s_fork + 2]
        # (the weld's load in the fork frame, R^T f; axial > 0: pulled off over the tips of the tines)
        lateral = math.hypot(f0, f1)
        if jaw_held:
            arrays[_PULL] = max(arrays[_PULL], axial)
            arrays[_PULL_SUM] += max(axial, 0.0)  # x timestep: the pull's impulse (FeedingSim.pull_off_impulse_Ns)
        total = math.sqrt(axial * axial + lateral * lateral)
        if arrays[_FRAG] > 0 and total > arrays[_BREAK]:
            eq_active[eq_fork] = 0
            if jaw_held:  # held by the teeth, the piece tears off the tines and stays in the mouth
                arrays[_WELD], arrays[_WELD + 1] = WELD_TORE_OFF, total
            else:
                arrays[_BROKEN] = 1.0
                arrays[_WELD], arrays[_WELD + 1] = WELD_BROKE, total
            return
        if axial > arrays[_RET] or lateral > arrays[_LAT] * arrays[_RET]:
            eq_active[eq_fork] = 0
            arrays[_WELD], arrays[_WELD + 1] = WELD_RELEASED, total
    if jaw_held:
        f_jaw = math.sqrt(efc_force[s_jaw] ** 2 + efc_force[s_jaw + 1] ** 2 + efc_force[s_jaw + 2] ** 2)
        if f_jaw > arrays[_GRIP]:
            eq_active[eq_jaw] = 0
            arrays[_WELD + 2], arrays[_WELD + 3] = WELD_SLIPPED, f_jaw


# bite_watch (int64): [food geom id, the person is closing on the food (0/1), both incisors touch it
# (0/1, while closing), the last step's contacts put the food on an upper / a lower incisor (0/1)]
BW_FOOD_GEOM, BW_CLOSING, BW_BOTH_TEETH, BW_UPPER_TEETH, BW_LOWER_TEETH = range(5)
TEETH_UPPER, TEETH_LOWER = 1, 2  # teeth_of_geom codes (0: not a tooth)


@njit(**JIT)
def watch_food_teeth(contact_words, geom_col, efc_col, efc_force, teeth_of_geom, bite_watch, eq_active, index,
                     arrays) -> None:
    """Whether this step's contacts put the food on an upper and on a lower incisor, into
    bite_watch (BW_UPPER_TEETH, BW_LOWER_TEETH; while closing, BW_BOTH_TEETH); and, while the fork
    alone holds the food (its weld on, the teeth's off), the largest normal force of the food on
    the incisors into arrays["bite_load_N"]: the fork's hold as the teeth feel it, pressing the food
    on them or resisting their bite. contact_words as for contact_totals (no contacts: a (0, n)
    array), teeth_of_geom: TEETH_* per geom."""
    food_geom = bite_watch[BW_FOOD_GEOM]
    upper = lower = False
    on_teeth_N = 0.0
    for i in range(contact_words.shape[0]):
        g1, g2 = contact_words[i, geom_col], contact_words[i, geom_col + 1]
        other = g2 if g1 == food_geom else (g1 if g2 == food_geom else -1)
        if other >= 0 and teeth_of_geom[other] != 0:
            upper |= teeth_of_geom[other] == TEETH_UPPER
            lower |= teeth_of_geom[other] == TEETH_LOWER
            adr = contact_words[i, efc_col]
            if adr >= 0:
                on_teeth_N += abs(efc_force[adr])
    bite_watch[BW_UPPER_TEETH] = upper
    bite_watch[BW_LOWER_TEETH] = lower
    if bite_watch[BW_CLOSING] != 0:
        bite_watch[BW_BOTH_TEETH] = upper and lower
    if eq_active[index[_I_EQF]] and not eq_active[index[_I_EQJ]]:
        arrays[_BITE_LOAD] = max(arrays[_BITE_LOAD], on_teeth_N)


@njit(**JIT)
def contact_totals(contact_words, geom_col, efc_col, efc_force, is_robot, group_of, totals, peak_N, window_peak_N,
                   impulse_Ns, dt_s) -> float:
    """Normal force (N) of the robot's contacts on each group of the person's geoms into totals,
    the groups' peaks (over the trial, and since the window began) and impulses updated; returns
    the sum over groups.

    contact_words: MjData's mjContact array as int32 words (ncon, sizeof(mjContact) / 4), with
    `geom[0]` at column geom_col and `efc_address` at efc_col. Elliptic cones (the scene's): a
    contact's first efc row is its normal force, what mj_contactForce returns as force[0]."""
    totals[:] = 0.0
    for i in range(contact_words.shape[0]):
        g1, g2 = contact_words[i, geom_col], contact_words[i, geom_col + 1]
        if is_robot[g1] and group_of[g2] >= 0:
            group = group_of[g2]
        elif is_robot[g2] and group_of[g1] >= 0:
            group = group_of[g1]
        else:
            continue
        adr = contact_words[i, efc_col]
        if adr >= 0:
            totals[group] += abs(efc_force[adr])
    total = 0.0
    for k in range(totals.shape[0]):
        total += totals[k]
        peak_N[k] = max(peak_N[k], totals[k])
        window_peak_N[k] = max(window_peak_N[k], totals[k])
        impulse_Ns[k] += totals[k] * dt_s
    return total


FOOD_GEOM_CODES = {"ellipsoid": 0, "box": 1, "cylinder_x": 2}


# person_percept's output (float64): the fork tip and the food's centre in the mouth frame, the
# height of the food's top there, the tip's world motion since the last turn and its speed, the jaw
# angle, the neck's offset (rest mouth frame), the robot's contact force on the person now, and
# 0/1 flags: the food is on the fork, it touches the upper / the lower incisors.
PERCEPT_LAYOUT = _offsets((
    ("tip_mouth_m", 3), ("food_mouth_m", 3), ("food_top_mouth_m", 1), ("tip_moved_world_m", 3), ("tip_speed_m_s", 1),
    ("jaw_rad", 1), ("neck_offset_m", 3), ("contact_N", 1), ("food_on_fork", 1), ("food_upper_teeth", 1),
    ("food_lower_teeth", 1),
))
PERCEPT_SIZE = max(stop for _, stop in PERCEPT_LAYOUT.values())
_I_MOUTH, _I_FOOD_BODY, _I_FOOD_CODE = INDEX_LAYOUT["mouth_site"][0], INDEX_LAYOUT["food_body"][0], INDEX_LAYOUT["food_geom_code"][0]
_I_JAW, _I_NECK, _I_TIP, _I_EQ_FORK = (INDEX_LAYOUT["jaw_qadr"][0], INDEX_LAYOUT["neck_qadr"][0], INDEX_LAYOUT["tip_site"][0],
                                       INDEX_LAYOUT["eq_fork_food"][0])
_HALF, _LAST_TIP, _LAST_T = (SIM_LAYOUT["food_half_extents_m"][0], SIM_LAYOUT["last_tip_world_m"][0],
                             SIM_LAYOUT["last_person_t_s"][0])
(_P_TIP, _P_FOOD, _P_TOP, _P_MOVED, _P_SPEED, _P_JAW, _P_NECK, _P_CONTACT, _P_ON_FORK, _P_UPPER,
 _P_LOWER) = (start for start, _ in PERCEPT_LAYOUT.values())
_BROKEN_AT = SIM_LAYOUT["food_broken"][0]


@njit(**JIT)
def person_percept(t_s, site_xpos, site_xmat, xpos, xmat, qpos, eq_active, index, arrays, bite_watch, contact_current,
                   out) -> None:
    """What the person senses at t_s, into out (PERCEPT_LAYOUT), from MjData's arrays, the sim's
    `index` and `arrays` (INDEX_LAYOUT, SIM_LAYOUT), the teeth contacts of the last mj_step
    (bite_watch, which reset clears) and the contact meter's current force. The food's top is
    FoodSpec.extent_m of its geom along the mouth's up axis plus the centre's height; the tip's
    speed is its world motion since the last turn over the time since then, and this turn becomes
    the last."""
    mouth_site, tip_site, food_body = index[_I_MOUTH], index[_I_TIP], index[_I_FOOD_BODY]
    for r in range(3):
        out[_P_MOVED + r] = site_xpos[tip_site, r] - arrays[_LAST_TIP + r]
        arrays[_LAST_TIP + r] = site_xpos[tip_site, r]
    moved = out[_P_MOVED:_P_MOVED + 3]
    elapsed = t_s - arrays[_LAST_T]
    # np.dot calls BLAS like numpy's @ (test_the_compiled_percept_is_the_plain_one holds them bit for bit)
    out[_P_SPEED] = math.sqrt(np.dot(moved, moved)) / elapsed if elapsed > 0 else 0.0
    arrays[_LAST_T] = t_s
    for i in range(3):
        tip = 0.0
        food = 0.0
        for r in range(3):
            R_ri = site_xmat[mouth_site, 3 * r + i]  # R^T (p - p_mouth)
            tip += R_ri * (site_xpos[tip_site, r] - site_xpos[mouth_site, r])
            food += R_ri * (xpos[food_body, r] - site_xpos[mouth_site, r])
        out[_P_TIP + i] = tip
        out[_P_FOOD + i] = food
    u = np.empty(3)  # the mouth's up axis in the food's frame: row 1 of R_mouth^T R_food
    for j in range(3):
        u[j] = (site_xmat[mouth_site, 1] * xmat[food_body, j] + site_xmat[mouth_site, 4] * xmat[food_body, 3 + j]
                + site_xmat[mouth_site, 7] * xmat[food_body, 6 + j])
    a = arrays[_HALF:_HALF + 3]
    code = index[_I_FOOD_CODE]
    if code == 0:
        extent = math.sqrt((a[0] * u[0]) ** 2 + (a[1] * u[1]) ** 2 + (a[2] * u[2]) ** 2)
    elif code == 1:
        extent = a[0] * abs(u[0]) + a[1] * abs(u[1]) + a[2] * abs(u[2])
    else:
        extent = a[0] * abs(u[0]) + a[1] * math.hypot(u[1], u[2])
    out[_P_TOP] = out[_P_FOOD + 1] + extent
    out[_P_JAW] = qpos[index[_I_JAW]]
    for r in range(3):
        out[_P_NECK + r] = qpos[index[_I_NECK + r]]
    out[_P_CONTACT] = contact_current[0]
    out[_P_ON_FORK] = 1.0 if eq_active[index[_I_EQ_FORK]] != 0 and arrays[_BROKEN_AT] == 0.0 else 0.0
    out[_P_UPPER] = float(bite_watch[BW_UPPER_TEETH])
    out[_P_LOWER] = float(bite_watch[BW_LOWER_TEETH])
