"""The GAM hook-disentangling manipulation task (thesis 6.3.3, Eq. 6.3; original-code-notes.md,
"GAM"), on the scenes of :mod:`envs_mjx.hooks.hook_scene`. Pure, vmappable functions on a recorded grasp.

An episode starts from a recorded grasp (:class:`Grasp`: an ``mjx.Data`` with the fingers closed
on a hook, and that hook's index), takes ``T`` = 3 discrete actions, then the straight lift of
:meth:`envs_mjx.hooks.hook_scene.HookScene.lift`. Action sets:

* **CM** (12, the thesis' policy): ±x, ±y, ±z translations of d_a = 0.05 m in the world frame,
  then ±30° (δ_a) rotations about the gripper tip's local x, y, z (the tip, the grasp centre, stays
  put), in the order +x, −x, +y, −y, +z, −z, +Rx, −Rx, +Ry, −Ry, +Rz, −Rz (world-frame
  translations as Fig. 6.4's caption and the notes; the 6.3.3 text says the tip frame's axes);
* **HM** (25, the baseline of Moosmann et al. 2021a): the tip moved to a point of the upper
  hemisphere of radius r = 0.035 m around it (world frame, orientation kept): 8 directions
  (azimuths k · 45°) on each of 3 rings at heights z = 0, r/3, 2r/3 (ring radius √(r² − z²), so
  every point is on the sphere), then the top point (0, 0, r);
* **SLM** (0 actions): no action, the lift alone (``T`` = 0).

Reward (Eq. 6.3, κ = −1, a = 10, b = −10), per step t: ``r_t = κ · d_obj_t + r_step``, d_obj_t the
mean displacement (m) of the non-grasped hook centres during the step; r_step = b when after the
action the grasped hook is no longer *held* (dropped) or its centre left the workspace (both end
the episode), a = +10 when after the last action the lift succeeds, 0 otherwise. The lift belongs
to the last step: its d_obj (the other hooks' displacement over lift and hold) and its a / 0 are
added to the last action's reward, which is a real termination (discount 0).

Observation (thesis 6.3.3 "State"), all in the world frame shifted to the workspace centre
:data:`envs_mjx.hooks.hook_scene.CENTRE`: per hook (scene order) its K keypoints (K × 3) and the quaternion of
its centre (4); then the gripper tip position (3) and quaternion (4), the finger width (1) and the
grasped hook's index as a one-hot (n_hooks). "3C": 3 · (9 + 4) + 8 + 3 = 50 values.

Choices and deviations:

* **Primitive timing**: each action moves the mocap target (the weld holds the full pose, so
  ``mocap_quat`` turns the gripper) linearly from the current mocap pose to the target over
  ``move_steps`` = 40 physics steps (0.16 s: 0.31 m/s, 3.3 rad/s, about the lift's 0.375 m/s),
  the rotation as ``q0 ⊗ exp(f · θ/2 · axis)``, f = (i + 1)/40, then holds it ``settle_steps`` = 20
  (0.08 s): 60 steps (0.24 s) per action. The Kuka arm's joint-space motion is not modelled.
  Targets are relative to the mocap (the commanded pose), not the lagging measured tip.
* **Table floor**: the scene's fingers pass through the table (:mod:`envs_mjx.gripper.scene`), the
  original's did not, so a −z move would push the fingers into the table and squeeze a hook lying
  on it out of the grasp (every table-top grasp then failed the stability test at −z). A
  translation therefore stops where the fingers' lowest points reach the table top (tip
  ``tip_floor`` = 0.013 m above it), or at the current height if the grasp is already lower, as
  the table would stop the original gripper. Rotations are not limited.
* **Held** (drop test, stability test): after an action, each of the two finger geoms has a contact
  with a geom of the grasped hook at distance < ``contact_tol`` = 1 mm (MJX's contact list of the
  last step; a finger whose contact with the hook the contact cap of :class:`HookConfig` dropped
  has no force on it either). A hook that falls during the lift is *dropped* for the metrics but
  earns 0, not −10 (the thesis counts "dropped while being lifted up" as a failed lift).
* **Workspace**: the grasped hook's centre must stay within xy ∈ [−0.15, 0.15]² of the workspace
  centre and at most 0.7 m above it (the notes' z > 0.7 read in the same centre frame; 3 steps of
  0.05 m cannot reach it). Checked after every action, not during the lift.
* **Movement metric** (GAP label y3): the sum of d_obj_t over the episode, lift included; for SLM
  it is the lift's alone. Quaternions are reported with w ≥ 0 (q and −q are one rotation).
* **Stability test** (6.4.1, used to keep recorded grasps): each of the 12 CM actions once, each
  from the grasp state (12 independent short rollouts, vmapped); the grasp is kept when the hook
  is held after every one. The thesis does not say whether they ran in sequence.
* **Physics** (MJX-JAX or MuJoCo Warp: the scene's ``impl``): the contact reads go through
  :meth:`envs_mjx.hooks.hook_scene.HookScene.contacts` (this world's contacts of MuJoCo Warp's
  shared pool), a stability rollout whose physics overflowed counts as not held, and an episode's
  outcome tells whether its physics overflowed (``Outcome.overflow``, ``GraspLabels.overflow``:
  the GAM stages leave such episodes out and count them).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from mujoco import mjx

from envs_mjx.hooks.hook_scene import CENTRE, HookScene
from envs_mjx.gripper.scene import TABLE_Z

ACTION_SETS = ("CM", "HM", "SLM")


@dataclasses.dataclass(frozen=True)
class ManipConfig:
    """Settings of the manipulation episode (thesis 6.3.3; see the module docstring)."""

    action_set: str = "CM"
    """one of ``ACTION_SETS``"""
    episode_steps: int = 3
    """actions per episode T (SLM: always 0)"""
    translation: float = 0.05
    """CM translation d_a (m)"""
    rotation_deg: float = 30.0
    """CM rotation δ_a (degrees)"""
    hm_radius: float = 0.035
    """HM hemisphere radius r (m)"""
    tip_floor: float = 0.013
    """a translation does not take the tip below this height above the table top (or below its
    current height, if lower): there the fingers' lowest points (0.013 m below the tip) reach it"""
    move_steps: int = 40
    """physics steps over which the mocap reaches an action's target"""
    settle_steps: int = 20
    """physics steps with the mocap still after an action"""
    contact_tol: float = 1e-3
    """a finger touches the grasped hook when a contact between them is closer than this (m)"""
    workspace_half: float = 0.15
    """the grasped hook's centre stays within ± this of the workspace centre in x and y (m)"""
    workspace_z: float = 0.7
    """… and at most this above it (m)"""
    kappa: float = -1.0
    """κ of Eq. 6.3, weight of the mean non-grasped hook movement"""
    success_reward: float = 10.0
    """a of Eq. 6.3: the lift succeeded"""
    fail_reward: float = -10.0
    """b of Eq. 6.3: dropped or out of the workspace"""


def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return jnp.stack([aw * bw - ax * bx - ay * by - az * bz,
                      aw * bx + ax * bw + ay * bz - az * by,
                      aw * by - ax * bz + ay * bw + az * bx,
                      aw * bz + ax * by - ay * bx + az * bw], -1)


def rotvec_quat(v: jax.Array) -> jax.Array:
    """The unit quaternion of rotation vector ``v`` (axis · angle); identity for v = 0."""
    angle = jnp.linalg.norm(v, axis=-1, keepdims=True)
    safe = jnp.where(angle > 0, angle, 1.0)
    return jnp.concatenate([jnp.cos(0.5 * angle), jnp.sin(0.5 * angle) * v / safe], -1)


def canonical(q: jax.Array) -> jax.Array:
    """``q`` with w ≥ 0."""
    return jnp.where(q[..., :1] < 0, -q, q)


def action_table(cfg: ManipConfig) -> np.ndarray:
    """(A, 6) primitives: world translation (3) and rotation vector in the tip frame (3)."""
    if cfg.action_set == "CM":
        eye = np.eye(3)
        trans = np.concatenate([np.stack([e, -e]) for e in eye]) * cfg.translation
        rot = np.concatenate([np.stack([e, -e]) for e in eye]) * np.deg2rad(cfg.rotation_deg)
        return np.concatenate([np.concatenate([trans, 0 * trans], 1),
                               np.concatenate([0 * rot, rot], 1)])
    if cfg.action_set == "HM":
        r = cfg.hm_radius
        phi = np.arange(8) * np.pi / 4
        pts = [np.stack([np.sqrt(r ** 2 - z ** 2) * np.cos(phi), np.sqrt(r ** 2 - z ** 2)
                         * np.sin(phi), np.full(8, z)], 1) for z in (0.0, r / 3, 2 * r / 3)]
        pts = np.concatenate(pts + [np.array([[0.0, 0.0, r]])])
        return np.concatenate([pts, np.zeros_like(pts)], 1)
    if cfg.action_set == "SLM":
        return np.zeros((0, 6))
    raise ValueError(f"unknown action set {cfg.action_set!r}; valid: {', '.join(ACTION_SETS)}")


@struct.dataclass
class Grasp:
    """A recorded grasp: the scene with the fingers closed on hook ``hook``."""

    data: mjx.Data
    hook: jax.Array          # () int32


@struct.dataclass
class ManipState:
    """The episode state after ``t`` actions."""

    data: mjx.Data
    hook: jax.Array          # () int32 grasped hook
    t: jax.Array             # () int32 actions taken
    obs: jax.Array
    reward: jax.Array        # reward of the last step (the lift's terms not included)
    done: jax.Array          # dropped or out: the episode ended before the lift
    dropped: jax.Array       # the grasped hook was not held after an action
    out: jax.Array           # the grasped hook's centre left the workspace
    movement: jax.Array      # Σ d_obj so far (m)
    ret: jax.Array           # Σ reward so far


class Outcome(NamedTuple):
    """An episode's result (thesis 6.4 metrics; the GAP labels are the first three)."""

    separated: jax.Array     # the lift succeeded (the grasped hook came up alone)
    dropped: jax.Array       # dropped after an action or during the lift
    movement: jax.Array      # Σ d_obj, lift included (m)
    out: jax.Array           # left the workspace
    carried: jax.Array       # the lift brought another hook along
    ret: jax.Array           # episode return Σ r_t
    overflow: jax.Array = False  # the physics ran out of room (MuJoCo Warp): unsound episode


class Episode(NamedTuple):
    """The T transitions of an episode (``valid``: taken before the episode ended)."""

    obs: jax.Array           # (T, obs_size)
    action: jax.Array        # (T,) int32
    reward: jax.Array        # (T,) lift terms on the last valid step
    next_obs: jax.Array      # (T, obs_size)
    discount: jax.Array      # (T,) 0 at the episode's end
    valid: jax.Array         # (T,) bool


class GraspLabels(NamedTuple):
    """Per-grasp action consequences (the fields of :class:`mjxa2.gam.gap.Labels`) and whether
    the episode's physics overflowed (its labels are unsound: MuJoCo Warp dropped contacts)."""

    separated: jax.Array
    dropped: jax.Array
    movement: jax.Array
    overflow: jax.Array = False


class HookManip:
    """The manipulation task on ``scene`` with action set ``cfg.action_set``."""

    def __init__(self, scene: HookScene, cfg: ManipConfig = ManipConfig()):
        self.scene, self.cfg = scene, cfg
        self.table = jnp.asarray(action_table(cfg), jnp.float32)
        self.num_actions = int(self.table.shape[0])
        self.episode_steps = 0 if cfg.action_set == "SLM" else cfg.episode_steps
        m = scene.mj_model
        self.finger_geoms = jnp.array([m.geom("finger_l").id, m.geom("finger_r").id])
        self.geom_body = jnp.asarray(m.geom_bodyid)
        self.hook_body = jnp.asarray(scene.hook_body)
        self.centre = jnp.array(CENTRE, jnp.float32)
        n, k = scene.n_hooks, len(scene.local_keypoints)
        self.obs_size = n * (3 * k + 4) + 8 + n

    # --- readers -------------------------------------------------------------------------------
    def observe(self, data: mjx.Data, hook: jax.Array) -> jax.Array:
        """The observation of the module docstring."""
        s, n = self.scene, self.scene.n_hooks
        kp = (s.keypoints(data) - self.centre).reshape(n, -1)
        g = s.gripper_qpos
        width = jnp.sum(data.qpos[s.finger_qpos])[None]
        return jnp.concatenate([
            jnp.concatenate([kp, canonical(s.hook_quat(data))], -1).reshape(-1),
            data.qpos[g:g + 3] - self.centre, canonical(data.qpos[g + 3:g + 7]), width,
            jax.nn.one_hot(hook, n)])

    def held(self, data: mjx.Data, hook: jax.Array) -> jax.Array:
        """Both fingers touch the grasped hook (a contact closer than ``contact_tol``)."""
        geom1, geom2, dist = self.scene.contacts(data)
        on_hook = lambda g: self.geom_body[g] == self.hook_body[hook]
        near = dist < self.cfg.contact_tol
        touch = lambda f: jnp.any(near & (((geom1 == f) & on_hook(geom2))
                                          | ((geom2 == f) & on_hook(geom1))))
        return touch(self.finger_geoms[0]) & touch(self.finger_geoms[1])

    def outside(self, data: mjx.Data, hook: jax.Array) -> jax.Array:
        """The grasped hook's centre left the workspace."""
        p = self.scene.hook_pos(data)[hook] - self.centre
        return jnp.any(jnp.abs(p[:2]) > self.cfg.workspace_half) | (p[2] > self.cfg.workspace_z)

    def other_movement(self, before: mjx.Data, after: mjx.Data, hook: jax.Array) -> jax.Array:
        """d_obj: mean displacement (m) of the non-grasped hook centres."""
        n = self.scene.n_hooks
        dist = jnp.linalg.norm(self.scene.hook_pos(after) - self.scene.hook_pos(before), axis=-1)
        return jnp.sum(jnp.where(jnp.arange(n) != hook, dist, 0.0)) / (n - 1)

    # --- motion --------------------------------------------------------------------------------
    def targets(self, mocap_pos: jax.Array, mocap_quat: jax.Array, action: jax.Array):
        """The mocap (position, quaternion) an action ends at from (mocap_pos, mocap_quat); the
        tip's height is kept above the table floor (``tip_floor``)."""
        prim = self.table[action]
        pos = mocap_pos + prim[:3]
        floor = jnp.minimum(mocap_pos[2], TABLE_Z + self.cfg.tip_floor)
        return pos.at[2].max(floor), quat_mul(mocap_quat, rotvec_quat(prim[3:]))

    def primitive(self, data: mjx.Data, action: jax.Array) -> mjx.Data:
        """Action ``action``: the mocap moved to its target over ``move_steps`` physics steps,
        then held for ``settle_steps``."""
        cfg = self.cfg
        rotvec = self.table[action, 3:]
        p0, q0 = data.mocap_pos[0], data.mocap_quat[0]
        p1, _ = self.targets(p0, q0, action)

        def body(i, d):
            f = jnp.minimum((i + 1.0) / cfg.move_steps, 1.0)
            q = quat_mul(q0, rotvec_quat(f * rotvec))
            d = d.replace(mocap_pos=d.mocap_pos.at[0].set(p0 + f * (p1 - p0)),
                          mocap_quat=d.mocap_quat.at[0].set(q))
            return mjx.step(self.scene.sys, d)

        return jax.lax.fori_loop(0, cfg.move_steps + cfg.settle_steps, body, data)

    def held_after(self, grasp: Grasp, action: jax.Array) -> jax.Array:
        """Whether the hook is still held after ``action`` from the grasp state (not where the
        physics overflowed: :meth:`envs_mjx.hooks.hook_scene.HookScene.physics_overflow`)."""
        d = self.primitive(grasp.data, action)
        return self.held(d, grasp.hook) & ~self.scene.physics_overflow(d)

    def stable(self, grasp: Grasp) -> jax.Array:
        """The recording stability test (thesis 6.4.1): the hook is held after each of the 12 CM
        actions, each run once from the grasp state. Uses this task's timing, any action set."""
        cm = self if self.cfg.action_set == "CM" else HookManip(
            self.scene, dataclasses.replace(self.cfg, action_set="CM"))
        return jnp.all(jax.vmap(lambda a: cm.held_after(grasp, a))(jnp.arange(cm.num_actions)))

    # --- episode -------------------------------------------------------------------------------
    def reset(self, grasp: Grasp) -> ManipState:
        hook = jnp.asarray(grasp.hook, jnp.int32)
        f = jnp.zeros((), bool)
        z = jnp.zeros((), jnp.float32)
        return ManipState(data=grasp.data, hook=hook, t=jnp.zeros((), jnp.int32),
                          obs=self.observe(grasp.data, hook), reward=z, done=f, dropped=f,
                          out=f, movement=z, ret=z)

    def step(self, s: ManipState, action: jax.Array) -> ManipState:
        """One action (a no-op once ``done``); the reward without the lift's terms."""
        cfg = self.cfg
        d = self.primitive(s.data, action)
        d = d.where(s.done, s.data)          # MuJoCo Warp's contact pool: the new call's
        move = self.other_movement(s.data, d, s.hook)
        dropped, out = ~self.held(d, s.hook) & ~s.done, self.outside(d, s.hook) & ~s.done
        fail = dropped | out
        r = jnp.where(s.done, 0.0, cfg.kappa * move + jnp.where(fail, cfg.fail_reward, 0.0))
        return s.replace(data=d, t=s.t + 1, obs=self.observe(d, s.hook), reward=r,
                         done=s.done | fail, dropped=s.dropped | dropped, out=s.out | out,
                         movement=s.movement + jnp.where(s.done, 0.0, move), ret=s.ret + r)

    def finish(self, s: ManipState) -> tuple[jax.Array, Outcome]:
        """The lift after the last action: (its reward terms, the episode's outcome). The
        outcome's ``overflow``: the physics of the episode (its actions, and its lift unless it
        had ended before) ran out of room (:meth:`HookScene.physics_overflow`, whose bits a
        step adds to the data's and :func:`mjxa2.gam.data.restore`'s fresh data clears)."""
        cfg = self.cfg
        lift = self.scene.lift(s.data, s.hook)
        live = ~s.done
        move = jnp.where(live, self.other_movement(s.data, lift.data, s.hook), 0.0)
        success = live & lift.success
        r = jnp.where(live, cfg.kappa * move, 0.0) + jnp.where(success, cfg.success_reward, 0.0)
        overflow = jnp.where(live, self.scene.physics_overflow(lift.data),
                             self.scene.physics_overflow(s.data))
        return r, Outcome(separated=success, dropped=s.dropped | (live & lift.dropped),
                          movement=s.movement + move, out=s.out, carried=live & lift.carried,
                          ret=s.ret + r, overflow=overflow)

    def rollout(self, grasp: Grasp, policy: Callable, key: jax.Array) -> tuple[Episode, Outcome]:
        """An episode from ``grasp`` with ``policy(obs, key) → action``: T actions, the lift."""
        def body(s, k):
            a = jnp.asarray(policy(s.obs, k), jnp.int32)
            s2 = self.step(s, a)
            ep = Episode(obs=s.obs, action=a, reward=s2.reward, next_obs=s2.obs,
                         discount=1.0 - (s2.done & ~s.done), valid=~s.done)
            return s2, ep

        s = self.reset(grasp)
        if not self.episode_steps:                 # SLM: the lift alone, no transitions
            z = jnp.zeros((0,))
            r_lift, outcome = self.finish(s)
            return Episode(jnp.zeros((0, self.obs_size)), z.astype(jnp.int32), z,
                           jnp.zeros((0, self.obs_size)), z, z.astype(bool)), outcome
        s, ep = jax.lax.scan(body, s, jax.random.split(key, self.episode_steps))
        r_lift, outcome = self.finish(s)
        ep = ep._replace(reward=ep.reward.at[-1].add(jnp.where(~s.done, r_lift, 0.0)),
                         discount=ep.discount.at[-1].set(0.0))
        return ep, outcome

    def label_grasps(self, policy_fn: Callable, states: Grasp,
                     batch_size: int | None = None) -> GraspLabels:
        """The GAP labels of a batch of grasps: a greedy ``policy_fn(obs) → action`` run once from
        each (thesis 6.4.1), ``batch_size`` grasps at a time (all at once by default), and
        whether each episode's physics overflowed (``overflow``: its labels are unsound)."""
        def one(g):
            _, o = self.rollout(g, lambda obs, k: policy_fn(obs), jax.random.PRNGKey(0))
            return GraspLabels(o.separated, o.dropped, o.movement, o.overflow)

        if batch_size is None:
            return jax.vmap(one)(states)
        return jax.lax.map(one, states, batch_size=batch_size)


def label_grasps(task: HookManip, policy_fn: Callable, states: Grasp,
                 batch_size: int | None = None) -> GraspLabels:
    """:meth:`HookManip.label_grasps` as a function."""
    return task.label_grasps(policy_fn, states, batch_size)
