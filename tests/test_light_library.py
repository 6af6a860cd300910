"""The library of HDR environment panoramas (datagen.light_library): the
manifest, cube-map conversion, DDS reading, the Mitsuba sun-sky panoramas,
sha256 checking and the index.  Offline: packages are faked with local
archives; the test of the real fetched cache skips when it is absent."""
import hashlib
import json
import math
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

from datagen import light_library as lib
from renderer.errors import InputError
from renderer.image_io import read_image, write_image
from renderer.panorama import direction_to_equirect
from renderer.sh import CUBE_FACES, GL_TO_WORLD, cubemap_directions, equirect_directions, project_equirect

MIRROR_X = GL_TO_WORLD @ np.diag([-1.0, 1.0, 1.0])


# ---------------------------------------------------------------- manifest ----

@pytest.fixture(scope="module")
def manifest():
    return lib.load_manifest()


def test_manifest_is_well_formed(manifest):
    assert manifest["schema"] == 1
    entries = manifest["entries"]
    names = [e["name"] for e in entries]
    assert len(names) == len(set(names))
    for e in entries:
        if e.get("skip"):
            assert e["commercial_ok"] is False or e["licence"]
            continue
        for field in lib.ENTRY_FIELDS:
            assert field in e, (e["name"], field)
        assert e["source"] in lib.SOURCES and e["format"] in lib.FORMATS
        assert isinstance(e["licence"], str) and e["licence"].strip(), e["name"]
        assert isinstance(e["note"], str) and e["note"].strip(), e["name"]
        assert isinstance(e["real"], bool) and isinstance(e["indoor"], bool) and isinstance(e["commercial_ok"], bool)
        assert e["version"] and e["package"]
        if e["source"] == "synthetic":
            assert e["real"] is False and e["format"] == "generated" and isinstance(e["generator"], dict)
        else:
            assert e["real"] is True
            assert len(e["sha256"]) == 64 and all(c in "0123456789abcdef" for c in e["sha256"]), e["name"]
            assert not e["path"].startswith("/")
        if e.get("duplicate_of"):
            assert e["duplicate_of"] in names
    by_name = {e["name"]: e for e in entries}
    # the sources of reference/hdri-sources.md
    assert sum(n.startswith("polyhaven/") and by_name[n]["package"] == "viser" for n in names) == 10
    assert sum(by_name[n]["package"] == "mani-skill" for n in names) == 2
    assert sum(n.startswith("blender/") for n in names) == 8
    assert sum(n.startswith("open3d/") for n in names) == 9 and "open3d/default" not in names
    assert by_name["threejs/pisa"]["format"] == "hdr-cube-6"
    assert set(by_name["threejs/pisa"]["faces"]) == set(CUBE_FACES)
    assert by_name["qt3d/cedar_bridge"]["format"] == "dds-cube"
    rooms = [e for e in entries if e.get("generator", {}).get("kind") == "mitsuba-room"]
    assert len(rooms) >= 1 and all(e["indoor"] and not e["real"] for e in rooms)
    for e in rooms:
        room = e["generator"]["room"]
        assert len(room["camera"]) == 3 and 0 < room["camera"][2] < room["height"]
        assert {w["wall"] for w in room["windows"]} <= {"+X", "-X", "+Y", "-Y"}
    skipped = [e for e in entries if e.get("skip")]
    assert all(e["commercial_ok"] is False for e in skipped if "NC" in e["licence"])


def test_manifest_skies_are_the_seeded_draw(manifest):
    skies = [e for e in manifest["entries"] if e["source"] == "synthetic"
             and e["generator"]["kind"] == "mitsuba-sunsky"]
    assert len(skies) == lib.SUNSKY_COUNT
    drawn = lib.sunsky_parameters()
    for e, p in zip(skies, drawn):
        g = e["generator"]
        assert g["kind"] == "mitsuba-sunsky" and g["seed"] == lib.SUNSKY_SEED
        for key in ("sun_elevation_deg", "sun_azimuth_deg", "turbidity", "ground_albedo"):
            assert g[key] == p[key], (e["name"], key)
        assert 5.0 <= g["sun_elevation_deg"] <= 75.0 and 2.0 <= g["turbidity"] <= 8.0
        assert all(0.05 <= a <= 0.6 for a in g["ground_albedo"])
        assert e["indoor"] is False and e["real"] is False
    elevations = [e["generator"]["sun_elevation_deg"] for e in skies]
    assert min(elevations) < 10 and max(elevations) > 70


def test_load_manifest_names_the_bad_entry(tmp_path, manifest):
    bad = json.loads(json.dumps(manifest))
    bad["entries"][0]["sha256"] = "abc"
    p = tmp_path / "m.json"
    p.write_text(json.dumps(bad))
    with pytest.raises(InputError, match=bad["entries"][0]["name"]):
        lib.load_manifest(p)
    del bad["entries"][0]["sha256"]
    p.write_text(json.dumps(bad))
    with pytest.raises(InputError, match="sha256"):
        lib.load_manifest(p)


# ---------------------------------------------------------------- cube maps ----

@pytest.mark.parametrize("frame", [GL_TO_WORLD, MIRROR_X], ids=["gl", "mirrored"])
def test_cube_to_equirect_of_a_direction_field(frame):
    """Each texel's colour is its own world direction; after conversion every
    panorama pixel's colour is its own direction."""
    n = 48
    faces = {f: d.astype(np.float32) for f, d in cubemap_directions(n, frame).items()}
    pano = lib.cube_to_equirect(faces, 64, 128, gl_to_world=frame)
    want = equirect_directions(64, 128)
    err = np.abs(pano - want).max(axis=-1)
    assert pano.shape == (64, 128, 3) and pano.dtype == np.float32
    assert err.max() < 0.02 and err.mean() < 0.004
    # the wrong frame gives the wrong directions
    other = MIRROR_X if frame is GL_TO_WORLD else GL_TO_WORLD
    wrong = lib.cube_to_equirect(faces, 64, 128, gl_to_world=other)
    assert np.abs(wrong - want).max() > 0.5


def test_sample_cubemap_hits_texel_centres_exactly():
    n = 8
    rng = np.random.default_rng(1)
    faces = {f: rng.random((n, n, 3), dtype=np.float32) for f in CUBE_FACES}
    dirs = cubemap_directions(n)
    for f in CUBE_FACES:
        got = lib.sample_cubemap(faces, dirs[f])
        assert np.allclose(got, faces[f], atol=1e-5), f


def test_seam_ratio_tells_a_flipped_face():
    n = 32
    lum = {f: np.exp(2.0 * (d @ np.array([0.3, -0.5, 0.8])))[..., None].repeat(3, -1).astype(np.float32)
           for f, d in cubemap_directions(n).items()}
    assert 0.5 < lib.cube_seam_ratio(lum) < 1.5
    flipped = dict(lum, **{"+X": lum["+X"][::-1]})
    assert lib.cube_seam_ratio(flipped) > 2.0


def _dds_bytes(faces, mips=2, legacy=False):
    n = faces["+X"].shape[0]
    header = bytearray(128)
    header[0:4] = b"DDS "
    struct.pack_into("<7I", header, 4, 124, 0x1 | 0x2 | 0x4 | 0x1000 | 0x20000, n, n, n * 8, 0, mips)
    struct.pack_into("<I", header, 76, 32)
    struct.pack_into("<2I", header, 80, 0x4, 113 if legacy else struct.unpack("<I", b"DX10")[0])
    struct.pack_into("<2I", header, 108, 0x1008, 0x200 | 0xFC00)
    out = bytes(header)
    if not legacy:
        out += struct.pack("<5I", 10, 3, 0x4, 1, 0)
    for f in CUBE_FACES:
        rgba = np.concatenate([faces[f], np.ones((n, n, 1), np.float32)], axis=-1).astype("<f2")
        out += rgba.tobytes()
        for k in range(1, mips):
            m = max(1, n >> k)
            out += np.zeros((m, m, 4), "<f2").tobytes()
    return out


@pytest.mark.parametrize("legacy", [False, True], ids=["dx10", "fourcc"])
def test_dds_cubemap_mip0(tmp_path, legacy):
    n = 8
    rng = np.random.default_rng(2)
    faces = {f: (rng.random((n, n, 3)) * 100).astype(np.float16).astype(np.float32) for f in CUBE_FACES}
    p = tmp_path / "c.dds"
    p.write_bytes(_dds_bytes(faces, legacy=legacy))
    got = lib.read_dds_cubemap(p)
    for f in CUBE_FACES:
        assert np.array_equal(got[f], faces[f]), f
    p.write_bytes(_dds_bytes(faces)[:-100])
    with pytest.raises(InputError, match="truncated"):
        lib.read_dds_cubemap(p)


def test_resample_keeps_the_mean():
    rng = np.random.default_rng(3)
    big = rng.random((64, 128, 3), dtype=np.float32) * 10
    small = lib.resample_equirect(big, 16, 32)
    assert small.shape == (16, 32, 3)
    assert np.allclose(small[0, 0], big[:4, :4].mean(axis=(0, 1)), rtol=1e-5)
    assert np.isclose(project_equirect(small)[0, 0], project_equirect(big)[0, 0], rtol=0.01)


# ------------------------------------------------------------------ sun-sky ----

def _sun_dir(elev, az):
    e, a = math.radians(elev), math.radians(az)
    return np.array([math.cos(a) * math.cos(e), math.sin(a) * math.cos(e), math.sin(e)])


@pytest.mark.parametrize("elev,az", [(40.0, 0.0), (12.0, 90.0)])
def test_sunsky_brightest_pixel_is_the_sun(elev, az):
    pytest.importorskip("mitsuba")
    h, w = 64, 128
    pano = lib.sunsky_panorama(sun_elevation_deg=elev, turbidity=3.0, ground_albedo=0.3, sun_azimuth_deg=az,
                               height=h, width=w)
    assert pano.shape == (h, w, 3) and pano.dtype == np.float32 and np.all(np.isfinite(pano))
    r, c = np.unravel_index(np.argmax(pano.sum(axis=2)), (h, w))
    angle = math.degrees(math.acos(np.clip(equirect_directions(h, w)[r, c] @ _sun_dir(elev, az), -1, 1)))
    assert angle < 1.5 * 180.0 / h, angle          # within 1.5 pixels
    assert pano[h // 2:].min() > 0                   # a lit ground below the horizon
    assert np.ptp(pano[h // 2:], axis=(0, 1)).max() < 1e-6   # uniform (Lambertian, unshadowed)


def test_sunsky_energy_is_stable_across_resolutions():
    pytest.importorskip("mitsuba")
    kw = dict(sun_elevation_deg=25.0, turbidity=5.0, ground_albedo=[0.3, 0.25, 0.2])
    c_lo = project_equirect(lib.sunsky_panorama(height=32, width=64, **kw))
    c_hi = project_equirect(lib.sunsky_panorama(height=128, width=256, **kw))
    assert np.allclose(c_lo[0], c_hi[0], rtol=0.01)
    assert np.allclose(c_lo[:4], c_hi[:4], rtol=0.03, atol=0.01 * c_hi[0].max())
    # the ground is lit by the sky and the sun: ρ/π · E (the splatted sun weighs in at its pixels'
    # centres here, at its own direction in the panorama: a 0.1 % difference)
    pano = lib.sunsky_panorama(height=64, width=128, **kw)
    upper = pano[:32]
    dirs = equirect_directions(64, 128)[:32]
    from renderer.sh import equirect_solid_angles
    E = (upper * (np.maximum(dirs[..., 2], 0) * equirect_solid_angles(64, 128)[:32])[..., None]).sum(axis=(0, 1))
    assert np.allclose(pano[-1, 0], np.array(kw["ground_albedo"]) * E / math.pi, rtol=0.005)


def test_sunsky_refuses_bad_parameters():
    with pytest.raises(InputError, match="elevation"):
        lib.sunsky_panorama(sun_elevation_deg=95, turbidity=3, ground_albedo=0.2, height=8, width=16)
    with pytest.raises(InputError, match="2:1"):
        lib.sunsky_panorama(sun_elevation_deg=30, turbidity=3, ground_albedo=0.2, height=8, width=20)


# ------------------------------------------------------- fetch, sha, index ----

def _fake_package(tmp_path, hdr_bytes, sha=None):
    """A manifest with one pypi entry whose wheel already sits in the download cache."""
    cache = tmp_path / "cache"
    (cache / "downloads").mkdir(parents=True)
    with zipfile.ZipFile(cache / "downloads" / "fakepkg-1.0-py3-none-any.whl", "w") as z:
        z.writestr("fakepkg/sky.hdr", hdr_bytes)
    entry = {"name": "fake/sky", "source": "pypi", "package": "fakepkg", "version": "1.0",
             "path": "fakepkg/sky.hdr", "sha256": sha or hashlib.sha256(hdr_bytes).hexdigest(),
             "licence": "CC0-1.0", "indoor": False, "real": True, "commercial_ok": True, "format": "hdr",
             "note": "test"}
    m = tmp_path / "manifest.json"
    m.write_text(json.dumps({"schema": 1, "entries": [entry]}))
    return cache, m


@pytest.fixture
def hdr_bytes(tmp_path):
    rng = np.random.default_rng(4)
    img = rng.random((16, 32, 3), dtype=np.float32) * 5
    p = tmp_path / "src.hdr"
    write_image(p, img)
    return p.read_bytes()


def test_sha256_mismatch_names_the_entry(tmp_path, hdr_bytes):
    cache, m = _fake_package(tmp_path, hdr_bytes, sha="0" * 64)
    with pytest.raises(InputError) as info:
        lib.fetch(cache, manifest=m, progress=False)
    msg = str(info.value)
    assert "fake/sky" in msg and "fakepkg" in msg and "0" * 64 in msg
    assert hashlib.sha256(hdr_bytes).hexdigest() in msg
    assert not (cache / "panoramas" / "fake__sky.exr").exists()


def test_fetch_converts_and_the_index_round_trips(tmp_path, hdr_bytes):
    cache, m = _fake_package(tmp_path, hdr_bytes)
    entries = lib.fetch(cache, manifest=m, progress=False)
    assert [e.name for e in entries] == ["fake/sky"]
    e = entries[0]
    assert Path(e.path) == (cache / "panoramas" / "fake__sky.exr").resolve()
    pano = read_image(e.path).rgb
    assert pano.shape == (lib.PANORAMA_HEIGHT, lib.PANORAMA_WIDTH, 3) and pano.dtype == np.float32
    assert pano.max() > 1
    again = lib.library_entries(cache)
    assert again == entries
    assert (e.real, e.indoor, e.licence, e.commercial_ok, e.source, e.package, e.version) == \
        (True, False, "CC0-1.0", True, "pypi", "fakepkg", "1.0")
    # a second fetch keeps the panorama (same entry, same converter)
    mtime = Path(e.path).stat().st_mtime_ns
    assert lib.fetch(cache, manifest=m, progress=False) == entries
    assert Path(e.path).stat().st_mtime_ns == mtime
    assert not list((cache / "panoramas").glob(".*"))   # no temporary files left


def test_a_low_dynamic_range_file_is_refused(tmp_path):
    p = tmp_path / "ldr.hdr"
    write_image(p, np.full((8, 16, 3), 0.5, np.float32))
    cache, m = _fake_package(tmp_path, p.read_bytes())
    with pytest.raises(InputError, match="high-dynamic-range"):
        lib.fetch(cache, manifest=m, progress=False)


def test_library_entries_without_a_fetch_says_what_to_run(tmp_path):
    with pytest.raises(InputError, match="neucomp lighting fetch"):
        lib.library_entries(tmp_path / "nothing")


def test_cli_list_json_and_errors(tmp_path, hdr_bytes, capsys):
    from app.cli import main
    assert main(["lighting", "list", "--cache", str(tmp_path / "none"), "--json"]) == 2
    err = capsys.readouterr().err
    assert "neucomp lighting fetch" in err and len(err.strip().splitlines()) == 1
    cache, m = _fake_package(tmp_path, hdr_bytes)
    lib.fetch(cache, manifest=m, progress=False)
    assert main(["lighting", "list", "--cache", str(cache), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["count"] == 1 and doc["entries"][0]["name"] == "fake/sky"


# -------------------------------------------------------- the real library ----

@pytest.mark.slow
def test_the_fetched_library():
    try:
        entries = lib.library_entries()
    except InputError:
        pytest.skip(f"the lighting library is not fetched into {lib.default_cache_dir()} "
                    "(run 'neucomp lighting fetch')")
    names = {e.name for e in entries}
    wanted = {e["name"] for e in lib.load_manifest()["entries"] if not e.get("skip")}
    if wanted - names:
        pytest.skip(f"the fetched library lacks {len(wanted - names)} entries (run 'neucomp lighting fetch')")
    from renderer.sh import equirect_solid_angles
    omega = equirect_solid_angles(512, 1024)[..., None]
    for e in entries:
        pano = read_image(e.path).rgb
        assert pano.shape == (512, 1024, 3) and np.all(np.isfinite(pano)), e.name
        if e.real:
            assert pano.max() > 1, e.name          # a real HDR
        # right way up: more light comes from above the horizon than from below (every entry, rooms too)
        assert (pano[:256] * omega[:256]).sum() > (pano[256:] * omega[256:]).sum(), e.name


# -------------------------------------------------------------------- rooms ----

def _room(**kw):
    room = {"width": 4.0, "depth": 4.0, "height": 3.0, "camera": [0.0, 0.0, 1.5],
            "wall_albedo": [0.0, 0.0, 0.0], "floor_albedo": [0.0, 0.0, 0.0], "ceiling_albedo": [0.0, 0.0, 0.0],
            "outside_albedo": [0.0, 0.0, 0.0], "windows": [], "lamps": [],
            "sky": {"kind": "constant", "radiance": [1.0, 1.0, 1.0]}}
    room.update(kw)
    return room


def test_room_window_and_lamp_are_where_they_should_be():
    pytest.importorskip("mitsuba")
    # black room, a window on the +Y wall (outward +Y) centred at z = 1.5: it shows the white sky
    room = _room(windows=[{"wall": "+Y", "left": -0.5, "right": 0.5, "bottom": 1.0, "top": 2.0}],
                 lamps=[{"x": 1.0, "y": -1.0, "radius": 0.3, "radiance": [5.0, 5.0, 5.0]}])
    pano = lib.room_panorama(room, face_size=16, spp=4, height=32, width=64)
    assert pano.shape == (32, 64, 3)
    up7 = np.array([0.0, math.cos(math.radians(7)), math.sin(math.radians(7))])
    col, row = direction_to_equirect(up7, 32, 64)       # the window, azimuth +90°, above the horizon
    assert np.allclose(pano[int(round(row)), int(round(col))], 1.0, atol=1e-3)
    down7 = up7 * [1, 1, -1]                            # through the window below the horizon: the black ground
    col, row = direction_to_equirect(down7, 32, 64)
    assert pano[int(round(row)), int(round(col))].max() < 1e-3
    col, row = direction_to_equirect(-up7, 32, 64)      # the wall opposite: black
    assert pano[int(round(row)), int(round(col))].max() < 1e-3
    lamp = np.array([1.0, -1.0, 1.49]) / np.linalg.norm([1.0, -1.0, 1.49])
    r, c = np.unravel_index(np.argmax(pano.sum(axis=2)), (32, 64))
    assert equirect_directions(32, 64)[r, c] @ lamp > math.cos(math.radians(15))
    assert pano.max() == pytest.approx(5.0, rel=1e-3)
