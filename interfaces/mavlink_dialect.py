"""The mrs-cosim MAVLink 2 dialect: generate its Python bindings once, import them everywhere.

The dialect lives in ``interfaces/mavlink/mrs_cosim.xml`` (with pinned copies of pymavlink's
``common.xml``, ``standard.xml`` and ``minimal.xml`` beside it). :func:`load` runs pymavlink's
mavgen with wire protocol 2.0 (mavgen's default, 1.0, silently drops every message id above 255)
into a cache folder keyed by a hash of the XML files, the pymavlink version and the generator
options, so an edited XML gets new bindings and an unchanged one is generated once per machine:

    $MRS_COSIM_CACHE_DIR            if set (tests use it)
    $XDG_CACHE_HOME/mrs-cosim       else, if XDG_CACHE_HOME is set
    ~/.cache/mrs-cosim              else
    <tempdir>/mrs-cosim-<uid>       if none of those is writable

Each generation happens in a private temporary folder that is renamed into place in one step
(``os.rename`` of a directory is atomic and fails if the target exists), so two processes racing
on a cold cache both end up importing one complete module. The generated module is compiled to a
``.pyc`` beside it at generation time: this environment sets ``PYTHONDONTWRITEBYTECODE=1``, and
without the pre-compiled file every process start would spend ~0.5 s compiling 1.8 MB of Python.

The module is imported as ``pymavlink.dialects.v20.mrs_cosim``, the name ``mavutil`` looks for,
so the codec, the link, ``mavutil.mavlink_connection(..., dialect="mrs_cosim")`` and
``mavlogdump.py`` all share one module object. Command line (see docs/mavlink.md)::

    python -m interfaces.mavlink_dialect path                  # print the generated module's path
    python -m interfaces.mavlink_dialect mdef DIR              # write DIR/v1.0/mrs_cosim.xml + includes
    python -m interfaces.mavlink_dialect mavlogdump [ARGS...]  # pymavlink's mavlogdump.py, dialect installed
"""
from __future__ import annotations

import contextlib
import hashlib
import importlib
import importlib.metadata
import importlib.util
import io
import os
import py_compile
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType
from typing import Optional, Sequence

#: Name of the dialect (the XML file stem and the generated module's name).
DIALECT_NAME = "mrs_cosim"
#: Folder holding the dialect XML and its pinned includes.
XML_DIR = Path(__file__).resolve().parent / "mavlink"
#: The dialect definition.
XML_PATH = XML_DIR / f"{DIALECT_NAME}.xml"
#: The included definitions, copied verbatim from pymavlink 2.4.50 ``dialects/v20``.
INCLUDE_FILES: tuple[str, ...] = ("common.xml", "standard.xml", "minimal.xml")
#: Package whose ``__path__`` receives the cache folder so that mavutil finds the module.
DIALECTS_PACKAGE = "pymavlink.dialects.v20"
MODULE_NAME = f"{DIALECTS_PACKAGE}.{DIALECT_NAME}"

#: MAVLink's payload limit (the length field is one byte).
MAX_PAYLOAD = 255

_WIRE_PROTOCOL = "2.0"
_LANGUAGE = "Python3"

_loaded: Optional[ModuleType] = None


class DialectError(RuntimeError):
    """The dialect could not be generated or imported (message names the file and the cause)."""


def _pymavlink_version() -> str:
    try:
        return importlib.metadata.version("pymavlink")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - vendored pymavlink
        import pymavlink

        return getattr(pymavlink, "__version__", "unknown")


def xml_files() -> list[Path]:
    """The dialect XML followed by its includes, all in :data:`XML_DIR`."""
    return [XML_PATH] + [XML_DIR / name for name in INCLUDE_FILES]


def content_hash() -> str:
    """16 hex digits of SHA-256 over the XML files, the pymavlink version and mavgen's options."""
    h = hashlib.sha256()
    h.update(f"pymavlink={_pymavlink_version()};wire={_WIRE_PROTOCOL};lang={_LANGUAGE};validate=1\n".encode())
    for path in xml_files():
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise DialectError(f"cannot read dialect file {path}: {exc}") from exc
        h.update(path.name.encode() + b"\0" + str(len(data)).encode() + b"\0" + data)
    return h.hexdigest()[:16]


def _writable_dir(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK | os.X_OK)


def cache_root() -> Path:
    """The folder holding generated bindings (see the module docstring for the search order)."""
    candidates: list[Path] = []
    if os.environ.get("MRS_COSIM_CACHE_DIR"):
        candidates.append(Path(os.environ["MRS_COSIM_CACHE_DIR"]))
    elif os.environ.get("XDG_CACHE_HOME"):
        candidates.append(Path(os.environ["XDG_CACHE_HOME"]) / "mrs-cosim")
    else:
        candidates.append(Path.home() / ".cache" / "mrs-cosim")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    candidates.append(Path(tempfile.gettempdir()) / f"mrs-cosim-{uid}")
    for c in candidates:
        if _writable_dir(c):
            return c
    raise DialectError("no writable cache folder for the MAVLink bindings; tried " + ", ".join(map(str, candidates)))


def module_dir(root: Optional[Path] = None) -> Path:
    """Folder of the generated module for the current XML content (it may not exist yet)."""
    return (root if root is not None else cache_root()) / f"mavlink-{content_hash()}"


def _module_file(d: Path) -> Path:
    return d / f"{DIALECT_NAME}.py"


def generate(output_py: Path) -> Path:
    """Run mavgen (MAVLink 2.0, Python3, XML validated) on :data:`XML_PATH` into ``output_py``.

    Returns ``output_py``. mavgen's progress chatter is swallowed and shown only on failure.
    """
    from pymavlink.generator import mavgen, mavparse

    opts = mavgen.Opts(str(output_py), wire_protocol=mavparse.PROTOCOL_2_0, language=_LANGUAGE, validate=True)
    chatter = io.StringIO()
    try:
        with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            ok = mavgen.mavgen(opts, [str(XML_PATH)])
    except Exception as exc:  # mavgen raises bare Exceptions for XML errors
        raise DialectError(f"mavgen failed on {XML_PATH}: {exc}\n{chatter.getvalue()}") from exc
    if not ok or not output_py.is_file():
        raise DialectError(f"mavgen failed on {XML_PATH}:\n{chatter.getvalue()}")
    return output_py


def ensure_generated(root: Optional[Path] = None) -> Path:
    """Generate the bindings into the cache unless already there; return the module's folder.

    Safe against concurrent callers: generation goes to a private temporary folder which is then
    renamed to ``mavlink-<hash>`` in one step; a loser of the race discards its copy.
    """
    root = root if root is not None else cache_root()
    final = module_dir(root)
    if _module_file(final).is_file():
        return final
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{final.name}-", dir=root))
    try:
        py = generate(_module_file(tmp))
        # Pre-compile: imports read the .pyc even under PYTHONDONTWRITEBYTECODE=1.
        py_compile.compile(str(py), cfile=importlib.util.cache_from_source(str(py)), doraise=True)
        (tmp / "SOURCE.txt").write_text(
            f"generated by interfaces/mavlink_dialect.py from {XML_PATH}\n"
            f"content hash {content_hash()}, pymavlink {_pymavlink_version()}, wire protocol {_WIRE_PROTOCOL}\n"
        )
        os.chmod(tmp, 0o755)  # mkdtemp makes it 0o700
        try:
            os.rename(tmp, final)
        except OSError:
            if not _module_file(final).is_file():  # not a lost race: a real failure
                raise
    except py_compile.PyCompileError as exc:
        raise DialectError(f"generated module does not compile: {exc}") from exc
    except OSError as exc:
        raise DialectError(f"cannot write the MAVLink bindings into {root}: {exc}") from exc
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


def install_path_hook(directory: Optional[Path] = None) -> Path:
    """Put the generated module's folder first on ``pymavlink.dialects.v20.__path__``.

    First, not last: a stale ``mrs_cosim.py`` that an MDEF run of mavutil may have generated into
    site-packages must not shadow the current one. Returns the folder.
    """
    directory = directory if directory is not None else ensure_generated()
    pkg = importlib.import_module(DIALECTS_PACKAGE)
    d = str(directory)
    if d in pkg.__path__:
        pkg.__path__.remove(d)
    pkg.__path__.insert(0, d)
    return directory


def load() -> ModuleType:
    """The generated dialect module (``pymavlink.dialects.v20.mrs_cosim``), generating it if needed.

    Cached per process; every caller gets the same module object, so message classes compare
    equal across the codec, the link and mavutil.
    """
    global _loaded
    if _loaded is not None:
        return _loaded
    directory = install_path_hook()
    try:
        module = importlib.import_module(MODULE_NAME)
    except Exception as exc:
        raise DialectError(f"cannot import {MODULE_NAME} from {directory}: {exc}") from exc
    where = Path(getattr(module, "__file__", "") or "").resolve().parent
    if where != directory.resolve():
        raise DialectError(
            f"{MODULE_NAME} was imported from {where}, not from the current bindings in {directory}: "
            "it was imported before load() was called; call interfaces.mavlink_dialect.load() first"
        )
    if getattr(module, "WIRE_PROTOCOL_VERSION", None) != _WIRE_PROTOCOL:
        raise DialectError(f"{module.__file__} is not MAVLink {_WIRE_PROTOCOL} bindings")
    # mavgen does not check the payload limit; an oversize message would fail only in pack().
    oversize = [f"{c.msgname} ({c.unpacker.size} B)" for c in module.mavlink_map.values() if c.unpacker.size > MAX_PAYLOAD]
    if oversize:
        raise DialectError(f"{XML_PATH}: payload over {MAX_PAYLOAD} bytes: " + ", ".join(oversize))
    _loaded = module
    return module


def use_with_mavutil() -> ModuleType:
    """Make ``pymavlink.mavutil`` use this dialect; returns the ``mavutil`` module.

    Sets ``MAVLINK20=1`` (mavutil reads it at import and in ``set_dialect``), installs the path
    hook and selects the dialect, so ``mavutil.mavlink_connection(url, dialect="mrs_cosim")`` and
    plain ``mavutil.mavlink_connection(url)`` both speak it.
    """
    os.environ["MAVLINK20"] = "1"
    load()
    from pymavlink import mavutil

    mavutil.set_dialect(DIALECT_NAME)
    return mavutil


def write_mdef(dest: Path | str) -> Path:
    """Write an MDEF folder: ``dest/v1.0/mrs_cosim.xml`` plus its includes. Returns ``dest``.

    For ``MDEF=dest mavlogdump.py --dialect mrs_cosim LOG``. Beware that mavutil then generates
    ``mrs_cosim.py`` into pymavlink's own ``dialects/v20`` folder (site-packages) and reuses that
    file forever, even after the XML changes; :func:`mavlogdump_command` avoids both.
    """
    dest = Path(dest)
    v10 = dest / "v1.0"
    v10.mkdir(parents=True, exist_ok=True)
    for path in xml_files():
        shutil.copyfile(path, v10 / path.name)
    return dest


def mavlogdump_command(args: Sequence[str]) -> list[str]:
    """argv running pymavlink's mavlogdump.py with this dialect installed, e.g.
    ``mavlogdump_command(["--dialect", "mrs_cosim", "run.tlog"])``."""
    return [sys.executable, "-m", "interfaces.mavlink_dialect", "mavlogdump", *args]


def _run_mavlogdump(args: Sequence[str]) -> int:
    """pymavlink's mavlogdump.py on ``args``, with ``--dialect mrs_cosim`` unless another is given
    (without it, our messages print as UNKNOWN_61000..61003)."""
    import runpy

    use_with_mavutil()
    args = list(args)
    if not any(a == "--dialect" or a.startswith("--dialect=") for a in args):
        args = ["--dialect", DIALECT_NAME, *args]
    sys.argv = ["mavlogdump.py", *args]
    try:
        runpy.run_module("pymavlink.tools.mavlogdump", run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 1
    except BrokenPipeError:  # `... | head`: stop quietly, as a shell tool should
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    usage = "usage: python -m interfaces.mavlink_dialect {path | mdef DIR | mavlogdump [ARGS...]}"
    if not argv:
        print(usage, file=sys.stderr)
        return 2
    cmd, rest = argv[0], argv[1:]
    try:
        if cmd == "path":
            print(_module_file(ensure_generated()))
            return 0
        if cmd == "mdef" and len(rest) == 1:
            print(write_mdef(rest[0]))
            return 0
        if cmd == "mavlogdump":
            return _run_mavlogdump(rest)
    except DialectError as exc:
        print(f"mavlink_dialect: error: {exc}", file=sys.stderr)
        return 1
    print(usage, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
