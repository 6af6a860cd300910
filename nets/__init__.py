"""The four networks of paper §3.4 and their training, export and inference.

Torch is imported only by the training side (:mod:`nets.models`,
:mod:`nets.losses`, :mod:`nets.pipeline`, :mod:`nets.train`,
:mod:`nets.export`); the run-time side (:mod:`nets.inference`,
:mod:`nets.evaluate`, :mod:`nets.layout`,
:mod:`nets.net_inputs`, :mod:`nets.dataset`) needs numpy, OpenCV and
onnxruntime only (SPEC §5).
"""
