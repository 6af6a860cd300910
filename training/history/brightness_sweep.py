"""'All effects' L1 with the lighting scaled by k, estimated and true.

Usage: .venv/bin/python training/brightness_sweep.py MODELS_DIR [SPLIT] [DATASET]

Prints, for k in 0.8 … 1.5, the mean over scenes of the mean |I − I_gt| of
the full composite (nets.evaluate.composites) under k × the light net's
estimate ("net") and under k × the scene's true lighting ("true").  A minimum
away from k = 1 under the true lighting means the layers under the true
lighting are biased against the path-traced I (resources/models/README.md).
"""
import sys

import numpy as np

from nets.dataset import open_split
from nets.evaluate import _LAYERS, _light_batch, _roughness, composites, image_errors, load_models

SCALES = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.5)


def main() -> None:
    models = load_models(sys.argv[1])
    data = open_split(sys.argv[3] if len(sys.argv) > 3 else "/work/datasets/ds1",
                      sys.argv[2] if len(sys.argv) > 2 else "val", progress=False)
    errors = {(mode, k): [] for mode in ("net", "true") for k in SCALES}
    for start in range(0, len(data), 16):
        batch = data.batch(np.arange(start, min(len(data), start + 16)), _LAYERS)
        rough = _roughness(models, batch["B"])
        for mode, c in (("net", _light_batch(models["light"], batch["B"])), ("true", batch["sh"].astype(np.float64))):
            for k in SCALES:
                image = composites(models, batch, c * k, rough)["all_effects"]
                errors[(mode, k)].append(image_errors(image, batch["I"])[0])
    for mode in ("net", "true"):
        print(f"{mode:5s}", "  ".join(f"x{k}: {np.concatenate(errors[(mode, k)]).mean():.5f}" for k in SCALES))


if __name__ == "__main__":
    main()
