"""Rendering throughput of the Panda camera and its cost inside rollouts.

Prints frames per second of the per-step ``CameraRenderer`` at 32×32, 64×64
and 96×96 (writing channels-first into a batch buffer, as ``sample`` does),
beside ``mujoco.Renderer`` and dm_control's ``Physics.render`` for comparison,
then the time to sample 4 conditions × 5 rollouts × T=100 with and without
64×64 images. Medians over repeats; MUJOCO_GL is egl unless set.

Run:  MUJOCO_GL=egl .venv/bin/python benchmarks/bench_rendering.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from agents.panda import PandaReachAgent, PandaReachConfig  # noqa: E402  (selects MUJOCO_GL first)
from agents.camera import CameraConfig, CameraRenderer  # noqa: E402
from agents.panda.model import CAMERA  # noqa: E402
import mujoco  # noqa: E402

from gps.controllers import LinearGaussianController  # noqa: E402


def frames_per_second(render, n_frames: int, repeats: int) -> float:
    """Median frames per second of ``render()`` over ``repeats`` runs of ``n_frames``."""
    render()  # warm up (first frame uploads the meshes)
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(n_frames):
            render()
        rates.append(n_frames / (time.perf_counter() - start))
    return statistics.median(rates)


def sampling_seconds(agent: PandaReachAgent, controller, noises, repeats: int) -> float:
    """Median seconds to sample every condition once with its noise (N, T, dU)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for condition, noise in enumerate(noises):
            agent.sample(controller, condition, noise)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--frames", type=int, default=300, help="frames per repeat")
    parser.add_argument("--rollouts", type=int, default=5)
    args = parser.parse_args()

    agent = PandaReachAgent(PandaReachConfig(T=100))
    model, data = agent.physics.model.ptr, agent.physics.data.ptr
    agent._reset(0)
    print(f"MUJOCO_GL={os.environ['MUJOCO_GL']}  mesh faces={model.nmeshface}  geoms={model.ngeom}  "
          f"offsamples={model.vis.quality.offsamples}")
    print(f"{'size':>7} {'CameraRenderer':>15} {'mujoco.Renderer':>16} {'dm_control':>11}   (frames/s)")
    for size in (32, 64, 96):
        camera = CameraRenderer(model, CameraConfig(height=size, width=size))
        batch_slot = np.empty((3, size, size), dtype=np.uint8)
        ours = frames_per_second(lambda: camera.render(data, out=batch_slot), args.frames, args.repeats)
        reference = mujoco.Renderer(model, size, size)
        scratch = np.empty((size, size, 3), dtype=np.uint8)

        def render_reference():
            reference.update_scene(data, camera=CAMERA)
            reference.render(out=scratch)

        theirs = frames_per_second(render_reference, args.frames, args.repeats)
        dm = frames_per_second(lambda: agent.physics.render(size, size, camera_id=CAMERA), args.frames, args.repeats)
        print(f"{size:>3}×{size:<3} {ours:>15.0f} {theirs:>16.0f} {dm:>11.0f}")
        camera.close()
        reference.close()

    T, dU, dX = agent.T, agent.dU, agent.dX
    controller = LinearGaussianController.from_covariance(
        K=np.zeros((T, dU, dX)), k=np.zeros((T, dU)), cov=np.tile(np.eye(dU), (T, 1, 1))
    )
    rng = np.random.default_rng(0)
    noises = [agent.make_noise(rng, args.rollouts) for _ in range(agent.n_conditions)]
    with_camera = PandaReachAgent(PandaReachConfig(T=100, camera=CameraConfig()))

    class ObservingController:
        """The same controller, accepting the observation a vision policy would get."""

        def act(self, t, x, noise, observation=None):
            return controller.act(t, x, noise)

    sampling_seconds(agent, controller, noises[:1], 1)  # warm up
    sampling_seconds(with_camera, ObservingController(), noises[:1], 1)
    plain = sampling_seconds(agent, controller, noises, args.repeats)
    imaged = sampling_seconds(with_camera, ObservingController(), noises, args.repeats)
    steps = agent.n_conditions * args.rollouts * T
    print(f"sampling {agent.n_conditions} conditions × {args.rollouts} rollouts × T={T} ({steps} steps):")
    print(f"  without images {plain:.3f} s   with 64×64 images {imaged:.3f} s   "
          f"ratio {imaged / plain:.2f}   image cost {(imaged - plain) / steps * 1e3:.2f} ms/step")


if __name__ == "__main__":
    main()
