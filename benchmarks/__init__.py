"""The benchmarks: figures printed by ``neucomp bench ...`` (never timed tests), kept
apart from the product packages as numpy and scipy keep theirs.

- :mod:`benchmarks.render`: the real-time layers (``neucomp bench render``);
- :mod:`benchmarks.datagen_speed`: the path tracer's overhead and scenes per minute (``bench datagen``);
- :mod:`benchmarks.networks`: the networks under onnxruntime (``bench nets``);
- :mod:`benchmarks.pipeline`: a graph's per-frame path through the engine (``bench pipeline``);
- :mod:`benchmarks.camera`: the camera estimate against known cameras (``bench camera``);
- :mod:`benchmarks.photo`: a new photo to the first full composite, per node (``bench photo``);
- :mod:`benchmarks.reference`: ours against Mitsuba 3 at equal noise, the speed-up (``bench reference``);
- :mod:`benchmarks.executor`: scenes per minute, local against Ray (``python -m benchmarks.executor``).

``make bench`` (tools/bench_compare.py) runs them against ``benchmarks/baseline.json``.
The app's drag benchmark (``bench gui``) is in :mod:`app.main`: it needs the window.
"""
