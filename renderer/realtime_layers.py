"""The layers of one real-time frame (:mod:`renderer.realtime`) and the raw composite.

Names follow SPEC section 3; full-resolution layers are (H, W, C), network
grid layers (h, w, C) (see :mod:`renderer.realtime_view`), float32, linear,
row 0 at the top.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import cv2
import numpy as np

from . import glossy
from .camera import PhotoCamera
from .compositing import blend
from .errors import InputError
from .frame_buffers import FRAMES
from .layer_support import EMPTY, known_support, mark_support
from .placement import Placement
from .sh import SH_COUNT

#: Albedo of the three reference floors (paper 3.1).
FLOOR_ALBEDO = 0.5


@dataclass(eq=False)
class RenderedLayers:
    """The layers of one frame (their meaning: :mod:`renderer.realtime`).

    Full resolution (H, W, C): ``colour`` (3, straight), ``alpha`` (1).
    Network resolution (h, w, C): ``shadow_inputs`` (9), ``raw_shadow``,
    ``sdiffn`` (``Σ c·S_n``), ``sdiffd`` (``Σ c·S_d``), ``rspec`` (3),
    ``mirror_coverage`` (``m (1 - A)``), ``sspecB``, ``rglossy`` (3),
    ``sglossyB``, ``refl_spec_input`` (3), ``refl_glossy_input`` (3).  All
    float32, linear, row 0 at the top.  ``basis`` (with ``per_basis``) maps
    ``C, Rspec, Rglossy, SspecB, SglossyB, Sdiffn, Sdiffd`` to (9, ., ., C)
    arrays in the world SH basis.  ``timings``: milliseconds per group
    (``glossy`` and ``colour_layers`` ran on the renderer's helper thread
    beside the GL draws, ``helper_wait`` is the GL thread waiting for them;
    ``total`` is the wall clock).  ``bounce_albedo``: the albedo of the
    Lambertian floor whose bounce lit ``colour`` (0: none).  ``lighting``:
    the monochrome SH lighting (9,) float64 of every layer but ``colour``
    when ``lighting_rgb`` (9, 3) float64, world frame, columns R, G, B, is
    set, else of every layer (``lighting_rgb`` None).  ``object_names``:
    the objects' names in drawing order, ``placements`` their placements
    (``placement`` is the first one's); ``object_masks`` (H, W, K): each
    object's coverage when there are several (None for one: ``alpha``).
    """

    width: int
    height: int
    net_width: int
    net_height: int
    lighting: np.ndarray
    camera: PhotoCamera
    placement: Placement
    bounce_albedo: float
    colour: np.ndarray
    alpha: np.ndarray
    shadow_inputs: np.ndarray
    raw_shadow: np.ndarray
    sdiffn: np.ndarray
    sdiffd: np.ndarray
    rspec: np.ndarray
    mirror_coverage: np.ndarray
    sspecB: np.ndarray
    rglossy: np.ndarray
    sglossyB: np.ndarray
    refl_spec_input: np.ndarray
    refl_glossy_input: np.ndarray
    basis: dict | None = None
    timings: dict = field(default_factory=dict)
    #: warnings about the scene for the node's report (a real box over an object)
    notes: list = field(default_factory=list)
    lighting_rgb: np.ndarray | None = None
    object_names: tuple = ("object",)
    placements: tuple = ()
    object_masks: np.ndarray | None = None

    _NET = ("Rspec", "Rglossy", "SspecB", "SglossyB", "Sdiffn", "Sdiffd")

    def combined(self) -> dict[str, np.ndarray]:
        """The combined layers under SPEC section 3 names, each at its native resolution."""
        return {"A": self.alpha, "C": self.colour, "Rspec": self.rspec, "Rglossy": self.rglossy,
                "SspecB": self.sspecB, "SglossyB": self.sglossyB, "Sdiffn": self.sdiffn,
                "Sdiffd": self.sdiffd}

    def to_layer_dict(self, size: str = "net") -> dict[str, np.ndarray]:
        """Layers under SPEC section 3/4 names for export.

        ``A``, ``C``, ``Rspec``, ``Rglossy``, ``SspecB``, ``SglossyB``,
        ``Sdiffn``, ``Sdiffd`` (combined under ``c``) and, when rendered per
        basis, ``<name>_sh<i>`` for i = 0..8 (the mattes are
        :meth:`mask_layers`, at full resolution).

        Parameters
        ----------
        size : {"net", "full", "native"}
            "net" (default, the networks' and the dataset's layout): ``A``
            area-averaged and ``C`` area-averaged premultiplied, then divided
            by that alpha, onto the network grid; "full": network-grid layers
            upsampled bilinearly to W x H (as the composite uses them),
            aligned with the photo; "native": each layer at its own
            resolution (not writable as one EXR).

        Returns
        -------
        dict of str to (., ., C) float32
        """
        if size not in ("full", "net", "native"):
            raise InputError(f"layer size: expected 'full', 'net' or 'native', got {size!r}")
        layers = dict(self.combined())
        if self.basis is not None:
            for name, stack in self.basis.items():
                for i in range(SH_COUNT):
                    layers[f"{name}_sh{i}"] = stack[i]
        out = {}
        for name, arr in layers.items():
            base = name.split("_sh")[0]
            if size == "full" and base in self._NET:
                arr = upsample(arr, self.width, self.height)
            elif size == "net" and base in ("A", "C"):
                arr = self._area_to_net(arr, premultiply=base == "C")

            out[name] = np.ascontiguousarray(arr, np.float32)
        return out

    def masks(self) -> np.ndarray:
        """Each object's coverage (H, W, K) float32 in [0, 1], in ``object_names`` order.

        Raises ``ValueError`` for several objects rendered without their masks
        (``render_scene(..., object_masks=False)``)."""
        if self.object_masks is not None:
            return self.object_masks
        if len(self.object_names) > 1:
            raise ValueError("these layers were rendered without the objects' masks (object_masks=False)")
        return self.alpha

    def mask_layers(self) -> "MaskLayers":
        """The mattes at full resolution: ``mask_<name>`` (H, W, 1) per object, its
        anti-aliased coverage (they sum to ``A``), and ``id`` (H, W, 1): the 1-based
        index in ``object_names`` of the object covering most of each pixel, 0 where
        none does (an object-index pass, like Blender's IndexOB).  Its ``objects``
        list says which id and layer each object has."""
        masks = self.masks()
        h, w, count = masks.shape
        # Outside the objects' rectangle every matte is 0 (renderer.layer_support): only the
        # rectangle is read, plane by plane (numpy's reductions over an innermost axis of 3
        # are strided loops: 37 ms a frame at 1280×720 for the max alone).
        box = known_support(masks) or (0, h, 0, w)
        win = (slice(box[0], box[1]), slice(box[2], box[3]))
        planes = [np.ascontiguousarray(masks[win][..., k], np.float32) for k in range(count)]

        def full(inside: np.ndarray) -> np.ndarray:
            layer = FRAMES.zeros((h, w, 1))
            if box != EMPTY:
                layer[win] = inside[..., None]
            return mark_support(layer, box)

        out = MaskLayers({f"mask_{layer_safe(name)}": full(planes[k]) for k, name in enumerate(self.object_names)})
        out.objects = self.objects_metadata()
        # the 1-based index of the object covering most of each pixel (the first of equals,
        # as argmax), 0 where none covers it
        best, ids = planes[0].copy(), (planes[0] > 0.0).astype(np.float32)
        for k in range(1, count):
            more = planes[k] > best
            np.copyto(best, planes[k], where=more)
            ids[more] = k + 1
        out["id"] = full(ids)
        return out

    def objects_metadata(self) -> list[dict]:
        """Per object: ``name``, ``id`` (its value in the ``id`` layer), mask ``layer``, ``placement``."""
        places = self.placements or (self.placement,)
        return [{"name": name, "id": k + 1, "layer": f"mask_{layer_safe(name)}", "placement": p.to_dict()}
                for k, (name, p) in enumerate(zip(self.object_names, places))]

    def _area_to_net(self, arr: np.ndarray, premultiply: bool) -> np.ndarray:
        size = (self.net_width, self.net_height)
        a = cv2.resize(self.alpha, size, interpolation=cv2.INTER_AREA).reshape(self.net_height, self.net_width, 1)
        if not premultiply:
            return a
        box = known_support(self.alpha)
        if box is None:
            prem = arr * self.alpha
        else:   # 0 outside the alpha's box: multiplied only inside it (the whole frame is 20x the work)
            y0, y1, x0, x1 = box
            prem = np.zeros(np.broadcast_shapes(arr.shape, self.alpha.shape), np.float32)
            prem[y0:y1, x0:x1] = arr[y0:y1, x0:x1] * self.alpha[y0:y1, x0:x1]
        c = cv2.resize(np.ascontiguousarray(prem), size, interpolation=cv2.INTER_AREA)
        c = c.reshape(self.net_height, self.net_width, -1)
        return np.where(a > 0, c / np.where(a > 0, a, 1.0), 0.0)

    def metadata(self) -> dict:
        """JSON-ready description for a layer-stack header.

        ``lighting``: the 9 monochrome coefficients; ``objects``: per object
        its ``name``, ``id`` (its value in the ``id`` layer), mask ``layer``
        and ``placement``; ``lighting_rgb`` (only
        when the colour layer was lit in RGB): 27 floats, coefficient-major
        (c0.R, c0.G, c0.B, c1.R, …).
        """
        meta = {"lighting": [float(x) for x in self.lighting], "camera": self.camera.to_dict(),
                "placement": self.placement.to_dict(), "floor_albedo": FLOOR_ALBEDO,
                "bounce_albedo": float(self.bounce_albedo),
                "glossy_alpha": glossy.GLOSSY_ALPHA, "net_size": [self.net_width, self.net_height],
                "size": [self.width, self.height]}
        meta["objects"] = self.objects_metadata()
        if self.lighting_rgb is not None:
            meta["lighting_rgb"] = [float(x) for x in np.asarray(self.lighting_rgb).reshape(-1)]
        return meta


class MaskLayers(dict):
    """The mattes by layer name (:meth:`RenderedLayers.mask_layers`), with ``objects``: the
    objects' names, ids, mask layers and placements for the stack's header."""

    objects: list


def layer_safe(name: str) -> str:
    """``name`` with every character an EXR layer name should not hold (anything but
    letters, digits, ``-`` and ``_``; ``.`` separates layer and channel) made ``_``."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", str(name)) or "_"


def upsample(layer: np.ndarray, width: int, height: int) -> np.ndarray:
    """Bilinear resize (``cv2.INTER_LINEAR``) of an (h, w, C) layer to (height, width, C) float32."""
    a = np.ascontiguousarray(layer, np.float32)
    if a.ndim == 2:
        a = a[..., None]
    c = a.shape[2]
    if a.shape[:2] == (height, width):
        return a.copy()
    return cv2.resize(a, (int(width), int(height)), interpolation=cv2.INTER_LINEAR).reshape(height, width, c)


def raw_composite(background: np.ndarray, layers: RenderedLayers) -> np.ndarray:
    """The "raw" composite of paper Table 2: no networks.

    ``blend(B, upsample(raw_shadow), A, C, upsample(rspec))`` (Eq. 1) with
    bilinear upsampling to full resolution.

    Parameters
    ----------
    background : (H, W, 3) float
        The photo, linear, the size the layers were rendered at.
    layers : RenderedLayers

    Returns
    -------
    (H, W, 3) float32
    """
    b = np.asarray(background, np.float32)
    if b.shape != (layers.height, layers.width, 3):
        raise InputError(f"background: shape {b.shape} does not match the layers' "
                         f"{layers.height} x {layers.width} x 3")
    s = upsample(layers.raw_shadow, layers.width, layers.height)
    r = upsample(layers.rspec, layers.width, layers.height)
    return blend(b, s, layers.alpha, layers.colour, r).astype(np.float32)
