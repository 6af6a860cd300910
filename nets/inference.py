"""Running the shipped ONNX networks with onnxruntime (no torch).

:func:`load_model` opens a model file once (sessions are kept per file
content) with 2 intra-op threads, and checks that it is the network it is
asked to be (inputs and outputs of :data:`nets.layout.NET_SPECS`), so a
missing, corrupt or wrong file fails with one message naming it.  The
``estimate_*`` / ``refine_*`` functions take and give (H, W, C) float32
layers as the node graph does, resample the inputs to network resolution
(area averaging when shrinking, bilinear when enlarging) and hand back
network-resolution outputs; :func:`resize` brings them to the photo size.
"""
from __future__ import annotations

import os
import threading
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from renderer.errors import InputError
from renderer.layer_support import resize_layer

from .layout import LIGHT_SIZE, NET_SHORT_SIDE, NET_SPECS, NetSpec, network_size

#: Threads per onnxruntime session (the machine's budget, SPEC targets).
INTRA_OP_THREADS = 2
HOW_TO_MAKE = ("make the models with 'neucomp train --data DATASET --stage all --out RUN' and "
               "'neucomp export RUN --out resources/models/'")


@dataclass
class NetModel:
    """An opened network: its session, spec and ONNX metadata."""

    path: str
    spec: NetSpec
    session: object
    metadata: dict = field(default_factory=dict)
    #: sessions with fewer intra-op threads, made on first use (by thread count)
    narrow: dict = field(default_factory=dict)
    #: the model cut at its frame-wide statistics (nets.region_run), made on first use;
    #: False: it cannot be cut
    split: object = None
    #: (statistics, box) sessions of :attr:`split`, by thread count
    boxed: dict = field(default_factory=dict)

    def session_for(self, threads: int | None):
        """The session with ``threads`` intra-op threads (None or
        :data:`INTRA_OP_THREADS` or more: the default one).  A branch of the graph
        that runs beside another gets a 1-thread session: two nets side by side on
        one thread each finish sooner than one after the other on two."""
        if threads is None or threads >= INTRA_OP_THREADS:
            return self.session
        with _LOCK:
            if threads not in self.narrow:
                self.narrow[threads] = _open_session(self.path, threads)
            return self.narrow[threads]

    def region_model(self):
        """This network cut at its frame-wide statistics (:class:`nets.region_run.SplitModel`),
        or None when it cannot run on a box of its grid."""
        with _LOCK:
            if self.split is None:
                from .region_run import cached_split
                self.split = cached_split(Path(self.path).read_bytes()) or False
            return self.split or None

    def run_in_box(self, box: tuple[int, int, int, int], threads: int | None = None,
                   **inputs: np.ndarray) -> dict[str, np.ndarray] | None:
        """Run on the box ``(x0, y0, x1, y1)`` (grid pixels, half-open) of NCHW float32 inputs
        of the whole grid: the frame-wide statistics from the whole inputs, the rest from
        the box's crops (:mod:`nets.region_run`).  Outputs by name, (N, C, y1 − y0, x1 − x0);
        None when the network cannot be cut (:meth:`region_model`)."""
        split = self.region_model()
        if split is None:
            return None
        key = INTRA_OP_THREADS if threads is None or threads >= INTRA_OP_THREADS else threads
        feeds = self._feeds(inputs)
        x0, y0, x1, y1 = box
        names = [t.name for t in self.spec.outputs]
        try:
            with _LOCK:
                if key not in self.boxed:
                    self.boxed[key] = (_open_session(split.statistics, key), _open_session(split.box, key))
                stats_session, box_session = self.boxed[key]
            stats = stats_session.run(list(split.statistic_names), {k: feeds[k] for k in split.statistic_inputs})
            crops = {k: np.ascontiguousarray(v[:, :, y0:y1, x0:x1]) for k, v in feeds.items()}
            crops.update(zip(split.statistic_names, stats))
            wanted = {i.name for i in box_session.get_inputs()}
            values = box_session.run(names, {k: v for k, v in crops.items() if k in wanted})
        except Exception as exc:  # onnxruntime raises its own exception types
            raise InputError(f"{self.path}: running the {self.spec.name} network failed ({exc})") from None
        return dict(zip(names, values))

    def _feeds(self, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The spec's inputs as contiguous float32 arrays (ValueError naming a missing one)."""
        feeds = {}
        for t in self.spec.inputs:
            if t.name not in inputs:
                raise ValueError(f"{self.spec.name} network: input {t.name!r} missing")
            feeds[t.name] = np.ascontiguousarray(inputs[t.name], dtype=np.float32)
        return feeds

    def run(self, threads: int | None = None, **inputs: np.ndarray) -> dict[str, np.ndarray]:
        """Run on NCHW float32 inputs named as in the spec; outputs by name.
        ``threads``: CPU threads to use (default :data:`INTRA_OP_THREADS`)."""
        feeds = self._feeds(inputs)
        names = [t.name for t in self.spec.outputs]
        try:
            values = self.session_for(threads).run(names, feeds)
        except Exception as exc:  # onnxruntime raises its own exception types
            raise InputError(f"{self.path}: running the {self.spec.name} network failed ({exc})") from None
        return dict(zip(names, values))


_MODELS: dict[tuple, NetModel] = {}
_LOCK = threading.Lock()


def load_model(path: str | os.PathLike, kind: str) -> NetModel:
    """Open the ONNX file of network ``kind`` (``light``, ``roughness``, ``shadow``, ``reflection``).

    Raises
    ------
    InputError
        The file is missing (the message says how to make it), is not a
        readable ONNX model, or has the inputs or outputs of another network.
    """
    spec = NET_SPECS[kind]
    name = os.fspath(path)
    p = Path(name)
    if not p.is_file():
        what = "is a folder, not a model file" if p.is_dir() else "does not exist"
        raise InputError(f"{kind} network model {name} {what}: {HOW_TO_MAKE}")
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns, kind)
    with _LOCK:
        if key in _MODELS:
            return _MODELS[key]
    try:
        session = _open_session(name, INTRA_OP_THREADS)
    except Exception as exc:
        raise InputError(f"{kind} network model {name} is not a readable ONNX model "
                         f"({type(exc).__name__}: {str(exc).strip()[:300]}); {HOW_TO_MAKE}") from None
    _check_signature(name, spec, session)
    meta = dict(session.get_modelmeta().custom_metadata_map)
    recorded = meta.get("neucomp_model")
    if recorded and recorded != kind:
        raise InputError(f"{name} is the {recorded} network, not the {kind} network")
    model = NetModel(name, spec, session, meta)
    with _LOCK:
        for old in [k for k in _MODELS if k[0] == key[0] and k[3] == kind]:
            del _MODELS[old]
        _MODELS[key] = model
    return model


def _open_session(path: str | bytes, threads: int):
    """An onnxruntime CPU session of an ONNX file (or serialised model) on ``threads`` threads."""
    import onnxruntime as ort
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.log_severity_level = 3
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])


def _check_signature(name: str, spec: NetSpec, session) -> None:
    def describe(args) -> str:
        return ", ".join(f"{a.name} {list(a.shape)}" for a in args)

    def fits(arg, t) -> bool:
        shape = list(arg.shape)
        rank = 4 if t.spatial else 2
        if len(shape) != rank or shape[1] != t.channels:
            return False
        if t.size is not None:
            return all(d in (t.size, None) or isinstance(d, str) for d in shape[2:])
        return True

    got_in, got_out = {a.name: a for a in session.get_inputs()}, {a.name: a for a in session.get_outputs()}
    want = [(t, got_in.get(t.name)) for t in spec.inputs] + [(t, got_out.get(t.name)) for t in spec.outputs]
    if len(got_in) != len(spec.inputs) or any(a is None or not fits(a, t) for t, a in want):
        expected = "inputs " + ", ".join(f"{t.name} {t.shape_text()}" for t in spec.inputs) + \
                   "; outputs " + ", ".join(f"{t.name} {t.shape_text()}" for t in spec.outputs)
        raise InputError(f"{name} does not have the shape of the {spec.name} network: it has inputs "
                         f"{describe(session.get_inputs())}; outputs {describe(session.get_outputs())}; "
                         f"expected {expected}")


# ------------------------------------------------------------------ resampling

#: Resample an (H, W, C) float32 layer: area averaging when both sides shrink, bilinear
#: otherwise (SPEC §1), the input itself when already that size.
resize = resize_layer


class _SameArrayMemo:
    """Remembers resampled copies of the last few arrays *objects*: graph
    values are never modified in place, so the same array object (the photo,
    served from the engine's cache every frame) has the same content."""

    def __init__(self, size: int = 4):
        self.size, self.entries, self.lock = size, [], threading.Lock()

    def resize(self, a: np.ndarray, width: int, height: int) -> np.ndarray:
        key = (a.shape, a.dtype.str, width, height)
        with self.lock:
            for ref, k, value in self.entries:
                if ref() is a and k == key:
                    return value
        value = resize(a, width, height)
        with self.lock:
            self.entries = [e for e in self.entries if e[0]() is not None][-(self.size - 1):]
            self.entries.append((weakref.ref(a), key, value))
        return value


_MEMO = _SameArrayMemo()


def resize_shared(a: np.ndarray, width: int, height: int) -> np.ndarray:
    """:func:`resize` of a graph value, remembered by array object: the photo
    resampled to the network grid once a frame, whichever node asks first.

    Parameters
    ----------
    a : (H, W, C) float32
        A graph value (never modified in place).
    width, height : int
        Target size in pixels.

    Returns
    -------
    (height, width, C) float32, shared: do not modify it.
    """
    return _MEMO.resize(a, width, height)


def _nchw(layer: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.moveaxis(np.asarray(layer, np.float32), -1, 0)[None])


def _hwc(tensor: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.moveaxis(tensor[0], 0, -1), dtype=np.float32)


def light_view(photo: np.ndarray, size: int = LIGHT_SIZE) -> np.ndarray:
    """The light net's view of a photo: its centre square resampled to
    ``size``² ((size, size, 3) float32); the centre keeps the vertical field
    of view the dataset's square images have."""
    h, w = photo.shape[:2]
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    return resize(photo[top:top + side, left:left + side], size, size)


# ------------------------------------------------------------------ the four networks

def estimate_light(model: NetModel, photo: np.ndarray, threads: int | None = None) -> np.ndarray:
    """Eq. 13: the photo's SH lighting, (9,) float64 (photo (H, W, 3) linear).

    ``threads`` here and in the other three: CPU threads for the network
    (:meth:`NetModel.run`)."""
    out = model.run(threads, B=_nchw(light_view(photo, LIGHT_SIZE)))
    return np.asarray(out["sh"][0], dtype=np.float64)


def estimate_roughness(model: NetModel, photo: np.ndarray,
                       short_side: int = NET_SHORT_SIDE,
                       threads: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 15 at network resolution: mask ``M`` (h, w, 1) and features ``F`` (h, w, K)."""
    w, h = network_size(photo.shape[1], photo.shape[0], short_side)
    out = model.run(threads, B=_nchw(_MEMO.resize(photo, w, h)))
    return _hwc(out["M"]), _hwc(out["F"])


def _run_within(model: NetModel, output: str, within: np.ndarray | None, threads: int | None,
                **inputs: np.ndarray) -> np.ndarray:
    """``output`` (h, w, C) of the network on the whole grid, or, with a support weight
    ``within`` (h, w, 1) and a network that can be cut (nets.region_run), on the box
    around the support only: zeros outside the box; inside it the whole grid's values
    to the box margin's rounding."""
    if within is not None:
        split = model.region_model()
        if split is not None:
            from .region_run import support_box
            h, w = within.shape[:2]
            channels = next(t.channels for t in model.spec.outputs if t.name == output)
            out = np.zeros((h, w, channels), np.float32)
            box = support_box(within, split.margin, split.multiple)
            if box is not None:
                x0, y0, x1, y1 = box
                out[y0:y1, x0:x1] = _hwc(model.run_in_box(box, threads, **inputs)[output])
            return out
    return _hwc(model.run(threads, **inputs)[output])


def refine_shadow(model: NetModel, photo: np.ndarray, shadow_inputs: np.ndarray,
                  threads: int | None = None, within: np.ndarray | None = None) -> np.ndarray:
    """Eq. 14: ``S`` (h, w, 1) at the size of ``shadow_inputs`` (h, w, 9);
    the photo is resampled to that size.

    ``within`` (h, w, 1) float32: a support weight (renderer.effect_support) the caller
    multiplies ``S`` by; the network then runs on the box around it only (zeros outside
    the box, see :mod:`nets.region_run`)."""
    h, w = shadow_inputs.shape[:2]
    return _run_within(model, "S", within, threads, B=_nchw(_MEMO.resize(photo, w, h)),
                       shadow_inputs=_nchw(shadow_inputs))


def refine_reflection(model: NetModel, features: np.ndarray, refl_glossy: np.ndarray,
                      refl_spec: np.ndarray, threads: int | None = None,
                      within: np.ndarray | None = None) -> np.ndarray:
    """Eq. 16: ``R'`` (h, w, 3) at the size of the reflection inputs (h, w, 3);
    the features are resampled to that size if they differ.  ``within``: as for
    :func:`refine_shadow`."""
    h, w = refl_glossy.shape[:2]
    if refl_spec.shape[:2] != (h, w):
        raise InputError(f"the glossy reflection input is {w}x{h} but the specular one is "
                         f"{refl_spec.shape[1]}x{refl_spec.shape[0]}")
    return _run_within(model, "R_prime", within, threads, F=_nchw(resize(features, w, h)),
                       refl_glossy=_nchw(refl_glossy), refl_spec=_nchw(refl_spec))
