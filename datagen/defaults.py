"""Defaults of ``neucomp datagen`` that its command line shows.

Kept apart, importing nothing, so that building neucomp's argument parser
does not load open3d, trimesh and scipy (seconds, and a Ctrl-C that lands
in trimesh's imports is swallowed by them).
"""

#: Train / val / test fractions of a dataset.
DEFAULT_SPLIT = (0.9, 0.05, 0.05)
#: Real panoramas kept out of training by default (for the networks' real-photo check).
DEFAULT_HOLDOUT = ("blender/courtyard", "blender/forest")
#: Scattering events per path.
DEFAULT_MAX_BOUNCES = 3
