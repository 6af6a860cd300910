"""Getting the panorama library's files (:mod:`datagen.light_library`): each package
downloaded with pip, npm or apt-get (or found installed), the files taken out of its
archive, and each one checked against the manifest's sha256.  Its names are importable
from :mod:`datagen.light_library` too.
"""
from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import os
import re
import subprocess
import sys
import tarfile
import tempfile
import zipfile
from pathlib import Path


from renderer.atomic import atomic_write_bytes
from renderer.errors import InputError
from renderer.sh import CUBE_FACES


def _sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# -------------------------------------------------------------- downloads ----

def _run(cmd: list[str], cwd: Path, what: str) -> None:
    try:
        proc = subprocess.run(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    except FileNotFoundError:
        raise InputError(f"lighting fetch: {what} needs '{cmd[0]}', which is not installed") from None
    if proc.returncode != 0:
        lines = [ln for ln in (proc.stderr or proc.stdout or "").strip().splitlines() if ln.strip()]
        last = lines[-1] if lines else f"exit status {proc.returncode}"
        raise InputError(f"lighting fetch: {what} failed ({' '.join(cmd)}): {last}")


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


def _find_download(folder: Path, source: str, package: str, version: str) -> Path | None:
    if not folder.is_dir():
        return None
    if source in ("pypi", "installed-pypi"):
        want = f"{_canonical(package)}-{version}-"
        hits = [p for p in folder.glob("*.whl") if _canonical(p.name.split("-")[0]) + "-" +
                p.name.split("-")[1] + "-" == want]
    elif source == "npm":
        stem = package.lstrip("@").replace("/", "-")
        hits = [folder / f"{stem}-{version}.tgz"]
    elif source == "debian":
        hits = list(folder.glob(f"{package}_{version.replace(':', '%3a')}_*.deb"))
    else:
        return None
    hits = [p for p in hits if p.is_file()]
    return sorted(hits)[0] if hits else None


def _download(folder: Path, source: str, package: str, version: str) -> Path:
    """The package archive in ``folder``, downloaded with the registry's client when missing."""
    found = _find_download(folder, source, package, version)
    if found is not None:
        return found
    folder.mkdir(parents=True, exist_ok=True)
    what = f"downloading {source} package {package} {version}"
    with tempfile.TemporaryDirectory(prefix=".download-", dir=folder) as tmp:
        t = Path(tmp)
        if source in ("pypi", "installed-pypi"):
            _run([sys.executable, "-m", "pip", "download", "--no-deps", "--disable-pip-version-check",
                  "--quiet", "-d", str(t), f"{package}=={version}"], t, what)
        elif source == "npm":
            _run(["npm", "pack", "--silent", f"{package}@{version}"], t, what)
        elif source == "debian":
            _run(["apt-get", "download", "-q", f"{package}={version}"], t, what)
        found = _find_download(t, source, package, version)
        if found is None:
            raise InputError(f"lighting fetch: {what}: the client finished but left no archive "
                             f"({', '.join(p.name for p in t.iterdir()) or 'nothing'})")
        final = folder / found.name
        os.replace(found, final)  # same folder: atomic
    return final


def _archive_members(archive: Path, source: str, paths: list[str]) -> dict[str, bytes]:
    """Bytes of ``paths`` (package-relative) inside a wheel, npm tarball or .deb."""
    want = set(paths)
    out: dict[str, bytes] = {}
    try:
        if source in ("pypi", "installed-pypi"):
            with zipfile.ZipFile(archive) as z:
                names = set(z.namelist())
                for p in want & names:
                    out[p] = z.read(p)
        elif source == "npm":
            with tarfile.open(archive, "r:gz") as t:
                for m in t:
                    if m.isfile() and m.name in want:
                        out[m.name] = t.extractfile(m).read()
        elif source == "debian":
            # dpkg-deb -x, limited to the wanted members (the data tarball streamed once)
            proc = subprocess.Popen(["dpkg-deb", "--fsys-tarfile", str(archive)], stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE)
            try:
                with tarfile.open(fileobj=proc.stdout, mode="r|") as t:
                    for m in t:
                        name = m.name[2:] if m.name.startswith("./") else m.name.lstrip("/")
                        if m.isfile() and name in want:
                            out[name] = t.extractfile(m).read()
                            if len(out) == len(want):
                                break
            finally:
                proc.stdout.close()
                proc.kill()
                proc.wait()
    except FileNotFoundError as exc:
        raise InputError(f"lighting fetch: reading {archive.name} needs {exc.filename}, which is not installed") \
            from None
    except (OSError, zipfile.BadZipFile, tarfile.TarError) as exc:
        raise InputError(f"lighting fetch: {archive} is corrupt ({exc}); delete it and fetch again") from None
    return out


def _installed_file(source: str, package: str, version: str, path: str) -> Path | None:
    """The file where it is already installed: open3d's resources in this
    environment, a Debian package's files under ``/``."""
    if source == "installed-pypi":
        top = path.split("/")[0]
        try:
            spec = importlib.util.find_spec(top)
            installed = importlib.metadata.version(package)
        except (ImportError, ValueError, importlib.metadata.PackageNotFoundError):
            return None
        if spec is None or not spec.submodule_search_locations or installed != version:
            return None
        p = Path(next(iter(spec.submodule_search_locations))).parent / path
        return p if p.is_file() else None
    if source == "debian":
        p = Path("/") / path
        return p if p.is_file() else None
    return None


def _entry_files(e: dict) -> list[tuple[str, str]]:
    """(package path, expected sha256) of each file an entry needs."""
    if e["format"] == "hdr-cube-6":
        return [(e["faces"][f]["path"], e["faces"][f]["sha256"]) for f in CUBE_FACES]
    return [(e["path"], e["sha256"])]


def _obtain_files(entries: list[dict], cache: Path) -> dict[str, dict[str, Path]]:
    """Verified local copies of the files of ``entries`` (which share one package).

    Returns ``{entry name: {package path: local file}}``.
    """
    first = entries[0]
    source, package, version = first["source"], first["package"], first["version"]
    extracted = cache / "extracted" / f"{package}-{version}"
    result: dict[str, dict[str, Path]] = {}
    pending: dict[str, list[tuple[dict, str]]] = {}
    for e in entries:
        result[e["name"]] = {}
        for path, sha in _entry_files(e):
            for candidate in (_installed_file(source, package, version, path), extracted / path):
                if candidate is not None and candidate.is_file() and _sha256_file(candidate) == sha:
                    result[e["name"]][path] = candidate
                    break
            else:
                pending.setdefault(path, []).append((e, sha))
    if not pending:
        return result
    archive = _download(cache / "downloads", source, package, version)
    data = _archive_members(archive, source, sorted(pending))
    for path, users in pending.items():
        e, sha = users[0]
        if path not in data:
            raise InputError(f"lighting fetch: {e['name']}: {path} is not in {package} {version} ({archive.name})")
        actual = _sha256_bytes(data[path])
        if actual != sha:
            raise InputError(f"lighting fetch: {e['name']}: {path} in {source} package {package} {version} has "
                             f"sha256 {actual}, the manifest expects {sha}")
        target = extracted / path
        target.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(target, data[path])
        for user, _ in users:
            result[user["name"]][path] = target
    return result


def _verify(e: dict, files: dict[str, Path]) -> None:
    """Check the sha256 of an entry's local files (the mismatch message names the entry)."""
    for path, sha in _entry_files(e):
        local = files.get(path)
        actual = _sha256_file(local) if local is not None and local.is_file() else "(missing)"
        if actual != sha:
            raise InputError(f"lighting fetch: {e['name']}: {path} in {e['source']} package {e['package']} "
                             f"{e['version']} has sha256 {actual}, the manifest expects {sha}")
