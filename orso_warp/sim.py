"""The batched simulator: MuJoCo Warp Model/Data for ``num_envs`` worlds, seen from torch.

Everything a task or a reward reads is a zero-copy torch view of a Warp array (``qpos``,
``qvel``, ``xpos``, ...). Views are written in place only (``copy_``, index assignment): the CUDA
graph captured at start-up replays on the addresses it saw, so rebinding any array would silently
detach it from the graph.

One ``step()`` = ``frame_skip`` physics steps, captured once as a graph (a CUDA graph on GPU; Warp
1.19 captures on the CPU too, which removes Python's per-kernel launch cost in tests). Body poses
(``xpos``/``xquat``) are refreshed only by ``forward_kinematics()``: the shipped tasks read qpos/qvel.
"""

from __future__ import annotations

import logging
from pathlib import Path

import mujoco
import mujoco_warp as mjw
import torch
import warp as wp

from orso_warp.cuda_graphs import no_garbage_collection
from orso_warp.task import PhysicsOptions  # defined with the task API; imported from here too

log = logging.getLogger(__name__)


class ModelError(ValueError):
    """An MJCF file that is missing, malformed, or uses something MuJoCo Warp cannot run."""


_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}
_SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}
_CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}


def _pick(table: dict, value: str, what: str):
    try:
        return table[value.lower()]
    except KeyError:
        raise ModelError(f"unknown {what} {value!r}; choose one of {sorted(table)}") from None


def load_mjcf(path: str | Path, options: PhysicsOptions | None = None) -> mujoco.MjModel:
    """Load an MJCF file for MuJoCo Warp: apply overrides, replace what MJWarp cannot run, or refuse.

    Raises ModelError naming the file and the problem (missing, malformed, unsupported feature).
    """
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"MJCF file not found: {path}")
    try:
        mjm = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as e:  # mujoco reports XML and compile errors as ValueError
        raise ModelError(f"malformed MJCF {path}: {e}") from None
    opt = options or PhysicsOptions()
    if opt.timestep is not None:
        mjm.opt.timestep = opt.timestep
    if opt.integrator is not None:
        mjm.opt.integrator = _pick(_INTEGRATORS, opt.integrator, "integrator")
    if opt.solver is not None:
        mjm.opt.solver = _pick(_SOLVERS, opt.solver, "solver")
    if opt.cone is not None:
        mjm.opt.cone = _pick(_CONES, opt.cone, "cone")
    if opt.iterations is not None:
        mjm.opt.iterations = opt.iterations
    if opt.ls_iterations is not None:
        mjm.opt.ls_iterations = opt.ls_iterations
    # What MuJoCo Warp cannot run but has an obvious stand-in: replace it and say so.
    if mjm.opt.solver == mujoco.mjtSolver.mjSOL_PGS:
        log.warning("%s: solver PGS is not supported by MuJoCo Warp; using Newton", path.name)
        mjm.opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    if mjm.opt.noslip_iterations > 0:
        log.warning("%s: noslip solver is not supported by MuJoCo Warp; noslip_iterations set to 0", path.name)
        mjm.opt.noslip_iterations = 0
    return mjm


def warp_device(device: str | None) -> str:
    """Resolve a device string: None picks CUDA when Warp sees a GPU, else the CPU."""
    if device is None or device == "auto":
        return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
    if device.startswith("cuda") and wp.get_cuda_device_count() == 0:
        raise RuntimeError(f"device {device!r} requested but Warp finds no CUDA device; use device='cpu'")
    if device != "cpu" and not device.startswith("cuda"):
        raise ValueError(f"device must be 'cpu', 'cuda' or 'cuda:N', got {device!r}")
    return "cuda:0" if device == "cuda" else device


@wp.kernel
def _unstable_worlds(
    overflow: wp.array(dtype=int),
    capacity_bits: int,
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    max_abs_qvel: float,
    bad: wp.array(dtype=bool),
):
    """Per world: capacity overflow flagged by MuJoCo Warp, a non-finite qpos, or |qvel| >= max (or NaN)."""
    i = wp.tid()
    b = (overflow[i] & capacity_bits) != 0
    for j in range(qpos.shape[1]):
        if not wp.isfinite(qpos[i, j]):
            b = True
    for j in range(qvel.shape[1]):
        if not (wp.abs(qvel[i, j]) < max_abs_qvel):  # NaN compares False, so NaN is caught
            b = True
    bad[i] = b


class BatchedSim:
    """``num_envs`` worlds of one MuJoCo model on one Warp device.

    Torch views (all (num_envs, ...), float32, on ``self.device``):
      qpos (N, nq), qvel (N, nv), ctrl (N, nu), act (N, na), time (N,),
      xpos (N, nbody, 3), xquat (N, nbody, 4) wxyz, subtree_com (N, nbody, 3), sensordata (N, nsensordata),
      qfrc_actuator (N, nv), overflow (N,) int32 bitmask set by MuJoCo Warp on contact/constraint overflow.
    """

    def __init__(
        self,
        mjm: mujoco.MjModel,
        num_envs: int,
        device: str | None = None,
        frame_skip: int = 1,
        nconmax: int | None = None,
        njmax: int | None = None,
        use_cuda_graph: bool = True,
    ):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if frame_skip < 1:
            raise ValueError(f"frame_skip must be >= 1, got {frame_skip}")
        self.mjm = mjm
        self.num_envs = num_envs
        self.frame_skip = frame_skip
        self.wp_device = warp_device(device)
        self.device = torch.device(self.wp_device)
        with wp.ScopedDevice(self.wp_device):
            try:
                self.m = mjw.put_model(mjm)
            except (NotImplementedError, ValueError) as e:
                name = mjm.names.split(b"\0", 1)[0].decode() or "<unnamed>"
                raise ModelError(f"MuJoCo Warp cannot run model {name!r}: {e}") from None
            self.d = mjw.make_data(mjm, nworld=num_envs, nconmax=nconmax, njmax=njmax)
            # Few solver iterations are a speed choice, not a fault: silence those warnings, keep the
            # capacity ones (they name the size to raise), and count capacity overflows per world.
            iters = mjw.OverflowType.ITERATIONS | mjw.OverflowType.LS_ITERATIONS
            self.m.opt.warn_overflow = int(mjw.OverflowType.ALL & ~iters)
            self._capacity_bits = int(mjw.OverflowType.ALL & ~iters)
            self._reset_mask_wp = wp.zeros(num_envs, dtype=bool)
        self.torch_stream: torch.cuda.Stream | None = None
        """Warp's stream on this device as a torch stream (None on the CPU)."""
        if self.device.type == "cuda":
            # Torch and Warp must share one stream, or torch reads race the graph's writes.
            self.torch_stream = wp.stream_to_torch(wp.get_device(self.wp_device).stream)
            torch.cuda.set_stream(self.torch_stream)
        t = wp.to_torch
        d = self.d
        self.qpos, self.qvel, self.ctrl, self.act = t(d.qpos), t(d.qvel), t(d.ctrl), t(d.act)
        self.time = t(d.time)
        self.xpos, self.xquat, self.subtree_com = t(d.xpos), t(d.xquat), t(d.subtree_com)
        self.sensordata, self.qfrc_actuator = t(d.sensordata), t(d.qfrc_actuator)
        self.overflow = t(d.overflow)
        self.qacc_warmstart = t(d.qacc_warmstart)
        self._reset_mask = t(self._reset_mask_wp)
        self.dt = float(mjm.opt.timestep) * frame_skip
        self._graphs: dict[str, object] = {}
        self.use_cuda_graph = use_cuda_graph
        self.reset_all()

    # -- the captured pieces --------------------------------------------------------------------
    def _physics(self) -> None:
        for _ in range(self.frame_skip):
            mjw.step(self.m, self.d)

    def _reset_masked(self) -> None:
        mjw.reset_data(self.m, self.d, reset=self._reset_mask_wp)

    def _kinematics(self) -> None:
        mjw.kinematics(self.m, self.d)
        mjw.com_pos(self.m, self.d)

    def _launch(self, name: str, fn, idempotent: bool = True) -> None:
        """Run ``fn`` eagerly, or as a graph captured on its first call (CUDA graph; Warp's CPU graphs too).

        The first call runs ``fn`` once outside the capture so its kernels are compiled and loaded;
        a non-idempotent ``fn`` (the physics step) has its state restored after that warm-up so the
        first call still advances the worlds exactly once.
        """
        with wp.ScopedDevice(self.wp_device):
            # Inside a torch CUDA graph capture (the env captures its whole step) the kernels join that
            # graph; a Warp graph cannot be launched into a capturing stream.
            capturing = self.device.type == "cuda" and torch.cuda.is_current_stream_capturing()
            if not self.use_cuda_graph or capturing:
                fn()
                return
            graph = self._graphs.get(name)
            if graph is None:
                saved = None if idempotent else self._integration_state()
                fn()
                if saved is not None:
                    for k, v in saved.items():
                        getattr(self, k).copy_(v)
                with no_garbage_collection(), wp.ScopedCapture() as cap:
                    fn()
                self._graphs[name] = graph = cap.graph
            wp.capture_launch(graph)

    # -- public API -------------------------------------------------------------------------------
    def step(self) -> None:
        """Advance every world by ``frame_skip`` physics steps (ctrl as currently written)."""
        self._launch("physics", self._physics, idempotent=False)

    def reset_worlds(self, mask: torch.Tensor) -> None:
        """MuJoCo reset (qpos0, zero velocity, time 0) of the worlds where ``mask`` (N,) bool is set.

        Does not run kinematics: the caller writes its initial state, then calls ``forward_kinematics``.
        """
        self._reset_mask.copy_(mask)
        self._launch("reset", self._reset_masked)

    def forward_kinematics(self) -> None:
        """Recompute body poses (xpos, xquat, subtree_com) from qpos for all worlds."""
        self._launch("kinematics", self._kinematics)

    def reset_all(self) -> None:
        self.reset_worlds(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        self.forward_kinematics()

    def unstable_worlds(self, max_abs_qvel: float = 1e4) -> torch.Tensor:
        """(N,) bool: worlds whose state overflowed capacity or went non-finite (diverged)."""
        bad = torch.empty(self.num_envs, dtype=torch.bool, device=self.device)
        wp.launch(
            _unstable_worlds,
            dim=self.num_envs,
            inputs=[self.d.overflow, self._capacity_bits, self.d.qpos, self.d.qvel, max_abs_qvel],
            outputs=[wp.from_torch(bad)],
            device=self.wp_device,
        )
        return bad

    def get_state(self) -> dict[str, torch.Tensor]:
        """A copy of the integration state of every world (enough to continue its trajectory)."""
        return self._integration_state()

    def _integration_state(self) -> dict[str, torch.Tensor]:
        return {
            "qpos": self.qpos.clone(),
            "qvel": self.qvel.clone(),
            "act": self.act.clone(),
            "ctrl": self.ctrl.clone(),
            "time": self.time.clone(),
            "qacc_warmstart": self.qacc_warmstart.clone(),
        }

    def set_state(self, state: dict[str, torch.Tensor]) -> None:
        for k, v in state.items():
            getattr(self, k).copy_(v)
        self.forward_kinematics()

    def body_id(self, name: str) -> int:
        i = mujoco.mj_name2id(self.mjm, mujoco.mjtObj.mjOBJ_BODY, name)
        if i < 0:
            raise KeyError(f"no body named {name!r} in the model")
        return i

    def joint_qpos_adr(self, name: str) -> int:
        i = mujoco.mj_name2id(self.mjm, mujoco.mjtObj.mjOBJ_JOINT, name)
        if i < 0:
            raise KeyError(f"no joint named {name!r} in the model")
        return int(self.mjm.jnt_qposadr[i])
