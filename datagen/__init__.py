"""Synthetic training data (paper 3.5): random scenes path-traced on open3d's
Embree ray casting into every layer of paper Table 1.

Modules: :mod:`datagen.scene` (random scenes), :mod:`datagen.lighting` (SH
light sources and random lightings), :mod:`datagen.ktx` (KTX 1 cube maps),
:mod:`datagen.wood` (procedural solid wood), :mod:`datagen.brdf` (GGX +
Lambertian), :mod:`datagen.geometry` (ray intersection), :mod:`datagen.tracer`
(the three render passes), :mod:`datagen.dataset` (scene files, manifest,
workers, resume), :mod:`datagen.preview` (contact sheet), :mod:`datagen.cli`
(``neucomp datagen``).
"""
