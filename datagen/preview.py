"""Contact sheet of a dataset, like paper Fig. 4: backgrounds above, final images below."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from renderer.errors import InputError
from renderer.image_io import write_image
from renderer.layer_stack import read_layer_stack

from .dataset import SCENES_DIR, finished_scenes, read_manifest, scene_file

PREVIEW_NAME = "preview.png"
#: Gap between tiles, pixels.
GAP = 2


def contact_sheet(out_dir: str | os.PathLike, *, count: int = 8, output: str | os.PathLike | None = None) -> Path:
    """Write a PNG with the ``B`` layers of up to ``count`` scenes in the top
    row and their ``I`` layers below (linear values clipped to [0, 1],
    sRGB-encoded), scenes in index order.

    Parameters
    ----------
    out_dir : path of a dataset folder.
    count : int, scenes shown (≥ 1).
    output : path, optional, default ``<out_dir>/preview.png``.

    Returns
    -------
    Path of the PNG.

    Raises
    ------
    InputError
        Not a dataset folder, no finished scene, or a scene file that cannot be read.
    """
    folder = Path(out_dir)
    if not folder.is_dir():
        raise InputError(f"datagen preview: {folder} is not a folder")
    manifest = read_manifest(folder)
    if manifest is None:
        raise InputError(f"datagen preview: {folder} has no {SCENES_DIR}/ and manifest.json; not a dataset folder")
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise InputError(f"datagen preview --count: must be a positive integer, got {count!r}")
    total = int(manifest.get("settings", {}).get("count", 0))
    done = sorted(finished_scenes(folder, total))[:count]
    if not done:
        raise InputError(f"datagen preview: {folder} has no finished scenes yet")
    tops, bottoms = [], []
    for k in done:
        stack = read_layer_stack(folder / scene_file(k))
        tops.append(stack.layer("B")[..., :3])
        bottoms.append(stack.layer("I")[..., :3])
    h = max(t.shape[0] for t in tops)
    w = max(t.shape[1] for t in tops)
    n = len(done)
    sheet = np.ones((2 * h + 3 * GAP, n * w + (n + 1) * GAP, 3), np.float32)
    for j, (top, bottom) in enumerate(zip(tops, bottoms)):
        x = GAP + j * (w + GAP)
        sheet[GAP:GAP + top.shape[0], x:x + top.shape[1]] = top
        sheet[2 * GAP + h:2 * GAP + h + bottom.shape[0], x:x + bottom.shape[1]] = bottom
    path = Path(output) if output is not None else folder / PREVIEW_NAME
    write_image(path, np.clip(sheet, 0.0, 1.0))
    return path
