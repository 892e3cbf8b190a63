"""Videos of Panda rollouts: each rollout replayed offscreen by the agent, then written by
:mod:`agents.video`."""

from __future__ import annotations

from pathlib import Path

from agents.video import Caption, write_clips


def write_rollout_video(agent, batches: list, conditions: list[int], path: Path, camera: str,
                        height: int = 240, width: int = 320, captions: list[Caption] | None = None,
                        layout: str = "sequence", decorations=None) -> Path:
    """Replay every rollout of ``batches`` offscreen with ``agent.render_frames`` (a
    ``agents.rollout.MujocoAgent``) and write them at the control rate (:func:`agents.video.write_clips`).

    Args:
        batches: rollouts, one ``SampleBatch`` per entry of ``conditions``.
        conditions: the condition each batch was sampled from.
        path: ``.mp4`` or ``.gif``.
        camera: a camera of the scene.
        captions: one per rollout (in batch, then sample order), drawn on its frames; None: none.
        layout: ``sequence`` or ``grid``.
        decorations: condition → the drawing-only additions of its frames (:mod:`agents.video_scene`);
            None: none.
    """
    clips = [agent.render_frames(batch.X[n], condition, height=height, width=width, camera=camera,
                                 decorate=None if decorations is None else decorations(condition))
             for batch, condition in zip(batches, conditions) for n in range(batch.N)]
    return write_clips(clips, path, 1.0 / agent.dt, captions=captions, layout=layout)
