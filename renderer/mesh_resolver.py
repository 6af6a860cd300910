"""Where a mesh file may read its companions from (:class:`ConfinedResolver`): material
libraries, textures and external buffers only from inside the mesh's own folder; an
absolute path, a URL, ``..`` or a symbolic link leading out is refused without being
opened.  Part of :mod:`renderer.objects`, which re-exports it.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

import trimesh
import trimesh.resolvers



class ConfinedResolver(trimesh.resolvers.FilePathResolver):
    """A trimesh resolver that reads referenced files only inside one folder.

    OBJ ``mtllib`` and ``map_Kd`` and glTF external buffers and images are
    fetched through it.  A reference is refused, without the file being
    opened, when it is an absolute path (POSIX, ``C:``, UNC) or a URL, when a
    path component is ``..``, or when, symbolic links resolved, it leads out
    of the folder.  Refusals are recorded in :attr:`refused` and raise
    ``PermissionError`` to trimesh, which then goes on without that asset.

    Parameters
    ----------
    source : str or Path
        The mesh file (its folder is the root) or a folder.
    refused : list of str, optional
        List to append refusals to (shared with namespaced resolvers).

    Attributes
    ----------
    root : Path
        The folder, resolved.
    refused : list of str
        ``"'<reference>' (<reason>)"`` per refused reference.
    """

    def __init__(self, source, refused: list | None = None):
        super().__init__(str(source))
        self.root = Path(self.parent).resolve()
        self.refused = [] if refused is None else refused

    def namespaced(self, namespace: str) -> "ConfinedResolver":
        """A resolver for a sub-folder, still confined to this root.

        Parameters
        ----------
        namespace : str
            Sub-folder, relative to this resolver's folder.

        Returns
        -------
        ConfinedResolver
        """
        self.target(namespace)   # refuses a namespace leading out
        sub = ConfinedResolver(self.root / namespace, self.refused)
        sub.root = self.root
        return sub

    def target(self, name: str) -> Path:
        """The file a reference names, if it is inside the folder.

        Parameters
        ----------
        name : str
            The reference as the mesh file writes it.

        Returns
        -------
        Path
            Resolved path inside :attr:`root` (it may not exist).

        Raises
        ------
        PermissionError
            The reference leads out of the folder (recorded in :attr:`refused`).
        """
        raw = str(name).strip()
        norm = raw.replace("\\", "/")
        reason = None
        if norm.startswith("/") or os.path.isabs(raw):
            reason = "an absolute path"
        elif re.match(r"[A-Za-z][A-Za-z0-9+.-]*:", norm):
            reason = "an absolute path or URL"
        elif ".." in norm.split("/"):
            reason = "'..' leads out of the mesh's folder"
        else:
            path = (Path(self.parent) / norm).resolve()   # resolves symlinks; opens nothing
            if not path.is_relative_to(self.root):
                reason = "a symbolic link out of the mesh's folder"
        if reason is not None:
            self.refused.append(f"{raw!r} ({reason})")
            raise PermissionError(f"{raw!r}: {reason}; only files inside {self.root} are read")
        return path

    def get(self, name: str) -> bytes:
        """The bytes of a referenced file inside the folder.

        Parameters
        ----------
        name : str
            The reference as the mesh file writes it.

        Returns
        -------
        bytes

        Raises
        ------
        PermissionError
            The reference leads out of the folder (nothing is opened).
        FileNotFoundError
            No such file inside the folder.
        """
        path = self.target(name)
        if not path.is_file():
            raise FileNotFoundError(str(name).strip())
        with open(path, "rb") as fh:
            return fh.read()
