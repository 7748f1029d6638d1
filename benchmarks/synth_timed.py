"""Time one synthetic recording's scene (its truth) and frames and print them as JSON, with
a digest of the frames and the truth: run by bench_synth.py in a subprocess, with this
tree's granflow or (PYTHONPATH first) another version's, so that both are measured alike.

    python synth_timed.py FRAMES OVERRIDE...
"""

from __future__ import annotations

import hashlib
import json
import sys
import time


def main(argv: list[str]) -> None:
    import granflow
    from granflow import config
    from granflow.synthetic.scene import Renderer, build_scene

    frames, overrides = int(argv[0]), tuple(argv[1:])
    cfg = config.load(None, overrides)
    build_scene(config.load(None, (*overrides, "cell.r_outer=70.0")))  # kernels loaded
    t = time.process_time()
    scene = build_scene(cfg)
    scene_cpu = time.process_time() - t
    renderer = Renderer(scene, cfg)
    digest = hashlib.sha256()
    digest.update(renderer.frame(0).tobytes())  # the first frame loads the render kernels
    t = time.process_time()
    for k in range(1, frames):
        digest.update(renderer.frame(k).tobytes())
    frame_cpu = (time.process_time() - t) / (frames - 1)
    for a in (scene.truth_r, scene.truth_omega, scene.truth_weight):
        digest.update(a.tobytes())
    print(json.dumps({"granflow": granflow.__file__, "grains": int(scene.is_grain.sum()),
                      "scene_cpu": scene_cpu, "frame_cpu": frame_cpu,
                      "digest": digest.hexdigest()}))


if __name__ == "__main__":
    main(sys.argv[1:])
