"""Checks of command-line inputs shared by the programs (stdlib only).

``hale-sitl`` (plant, analyses, fly) and the bundled autopilot both refuse a bad
folder or link in one line before doing any work; the autopilot is flight
software and must not import the simulator's CLI modules, so the checks live
here, below both.  Each returns the problem as one line, or None, and creates
nothing on disk.
"""

from __future__ import annotations

import tempfile
from pathlib import Path


def writable_folder_problem(opt: str, path) -> str | None:
    """Why files cannot be written in folder ``path`` (created if missing),
    or None.  Nothing is created: the nearest existing ancestor is probed
    with an unnamed temporary file."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        return f"{opt} {path}: exists and is not a folder"
    existing = path.absolute()
    for _ in range(len(existing.parts)):
        if existing.exists():
            break
        existing = existing.parent
    if not existing.is_dir():
        return f"{opt} {path}: {existing} is not a folder"
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as e:
        what = "the folder" if existing == path.absolute() else f"cannot create it: {existing}"
        return f"{opt} {path}: {what} is not writable"
    return None


def link_problem(opt: str, url: str, held: list) -> str | None:
    """Why ``url`` cannot be opened (bad string, unknown host, port in use),
    or None.  A listening socket is bound and kept in ``held`` (so that
    ``--hil`` and ``--gcs`` on one port collide here too); the caller closes
    them."""
    import socket

    from hale_sitl.mavlink.transport import parse_url

    try:
        kind, host, port = parse_url(url)
    except ValueError as e:
        return f"{opt}: {e}"
    if kind == "udpout" and port == 0:
        return f"{opt} {url}: udpout needs the remote's port (port 0 is only for udpin/tcpin)"
    try:
        socket.getaddrinfo(host, port, socket.AF_INET)
    except OSError as e:
        return f"{opt} {url}: host {host!r} cannot be resolved ({e.strerror or e})"
    if kind == "udpout":
        return None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM if kind == "udpin" else socket.SOCK_STREAM)
    held.append(sock)
    try:
        if kind == "tcpin":
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the link itself
        sock.bind((host, port))
    except OSError as e:
        return f"{opt} {url}: cannot listen on {host}:{port} ({e.strerror or e})"
    return None


def writable_file_problem(opt: str, path) -> str | None:
    """Why file ``path`` cannot be written (its folder must exist), or None;
    nothing is created."""
    p = Path(path)
    if p.is_dir():
        return f"{opt} {p}: is a folder"
    parent = p.absolute().parent
    if not parent.is_dir():
        return f"{opt} {p}: folder {parent} does not exist"
    return writable_folder_problem(opt, parent)


def signing_problem(gcs_file, hil_file, no_gcs: bool, gcs_link: str = "the GCS link") -> str | None:
    """Why the ``--signing-passphrase-file`` / ``--hil-signing-passphrase-file`` flags cannot be used
    (unreadable or empty passphrase, a GCS key without a GCS link), or None."""
    from hale_sitl.mavlink.signing import key_from_file

    if gcs_file is not None:
        try:
            key_from_file(gcs_file)
        except ValueError as e:
            return str(e)
        if no_gcs:
            return f"--signing-passphrase-file signs {gcs_link}: drop --no-gcs"
    if hil_file is not None:
        try:
            key_from_file(hil_file)
        except ValueError as e:
            return str(e).replace("--signing-passphrase-file", "--hil-signing-passphrase-file", 1)
    return None


__all__ = ["link_problem", "signing_problem", "writable_file_problem", "writable_folder_problem"]
