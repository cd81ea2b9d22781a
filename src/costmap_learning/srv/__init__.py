"""ROS 1 service types of costmap_learning, generated with genpy from the ``.srv`` files beside this module.

Importing this package generates the Python classes on first use and imports them:

- ``GetCostmap``, ``GetCostmapRequest``, ``GetCostmapResponse`` (SPEC 5.1, MD5 fa8128cd...)
- ``GetSymbolicLocation``, ``GetSymbolicLocationRequest``, ``GetSymbolicLocationResponse``
  (SPEC 5.1, MD5 f99e5ce5...)
- ``GetCostmapGrid``, ``GetCostmapGridRequest``, ``GetCostmapGridResponse`` (this project's raster service)
- ``AddDemonstrations``, ``AddDemonstrationsRequest``, ``AddDemonstrationsResponse`` and ``ModelInfo``,
  ``ModelInfoRequest``, ``ModelInfoResponse`` (this project's services for learning while serving)

The generated code is never committed. It is written once into a cache directory,
``$COSTMAP_LEARNING_GENPY_CACHE`` if set, else ``$XDG_CACHE_HOME/costmap_learning/genpy`` (default
``~/.cache``), in a subdirectory named by a hash of the ``.srv`` files, their message dependencies and the
genpy version, so that editing a definition or upgrading genpy regenerates it. Generation writes into a
temporary directory and renames it into place, so processes that import at the same time do not see each
other's half-written files. The cache directory is appended to this package's ``__path__``, which makes the
generated modules ordinary submodules (``costmap_learning.srv._GetCostmap``) for ``rosservice``, ``rospy``
and pickling alike.

This module imports only genpy, genmsg and the message packages the definitions use (geometry_msgs); it
must stay light because ``rosservice`` imports it to call the node.

Where ``costmap_learning`` is imported through a sourced catkin workspace, this module is not used:
``catkin_make`` generates the same classes into the devel space's ``costmap_learning/srv``, and the relay
``__init__.py`` that ``CMakeLists.txt`` writes beside it (``cmake/devel_relay.py.in``) puts the devel
directory first on ``costmap_learning.__path__``, so ``costmap_learning.srv`` is the catkin-generated module.
Import only the generated names listed above from ``costmap_learning.srv``; they are the same either way.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # generated when this module is imported; to a type checker they are Any
    GetCostmap: Any
    GetCostmapRequest: Any
    GetCostmapResponse: Any
    GetSymbolicLocation: Any
    GetSymbolicLocationRequest: Any
    GetSymbolicLocationResponse: Any
    GetCostmapGrid: Any
    GetCostmapGridRequest: Any
    GetCostmapGridResponse: Any
    AddDemonstrations: Any
    AddDemonstrationsRequest: Any
    AddDemonstrationsResponse: Any
    ModelInfo: Any
    ModelInfoRequest: Any
    ModelInfoResponse: Any

_PACKAGE = "costmap_learning"
_SRV_DIR = Path(__file__).resolve().parent
_SERVICES = ("GetCostmap", "GetSymbolicLocation", "GetCostmapGrid", "AddDemonstrations", "ModelInfo")
_COMPLETE_MARKER = "COMPLETE"
_SEPARATOR = "=" * 80

__all__ = [
    "AddDemonstrations",
    "AddDemonstrationsRequest",
    "AddDemonstrationsResponse",
    "GetCostmap",
    "GetCostmapGrid",
    "GetCostmapGridRequest",
    "GetCostmapGridResponse",
    "GetCostmapRequest",
    "GetCostmapResponse",
    "GetSymbolicLocation",
    "GetSymbolicLocationRequest",
    "GetSymbolicLocationResponse",
    "ModelInfo",
    "ModelInfoRequest",
    "ModelInfoResponse",
]


class ServiceGenerationError(ImportError):
    """The service classes could not be generated from the ``.srv`` files."""


def _cache_root() -> Path:
    explicit = os.environ.get("COSTMAP_LEARNING_GENPY_CACHE")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / _PACKAGE / "genpy"


def _genpy_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("genpy")
    except PackageNotFoundError:  # a genpy without distribution metadata: fall back to its file's date
        import genpy

        return str(getattr(genpy, "__version__", "unknown")) + ":" + str(Path(genpy.__file__).stat().st_mtime)


def _split_full_text(full_text: str, full_name: str) -> dict[str, str]:
    """Split a genpy ``_full_text`` into ``{type name: definition}``.

    genpy concatenates a message's definition with those of its dependencies, each one introduced by a
    separator line of 80 ``=`` and a line ``MSG: package/Type``.
    """
    parts = full_text.split("\n" + _SEPARATOR + "\n")
    texts = {full_name: parts[0]}
    for part in parts[1:]:
        head, _, body = part.partition("\n")
        if head.startswith("MSG: "):
            texts[head[len("MSG: ") :].strip()] = body
    return texts


def _msg_dirs(package: str) -> list[Path]:
    """Directories where the ``.msg`` files of *package* may be installed."""
    roots = [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    candidates = [root / package / "msg" for root in roots]
    candidates += [Path("/usr/share") / package / "msg"]
    candidates += sorted(Path("/opt/ros").glob(f"*/share/{package}/msg"))
    return [c for c in candidates if c.is_dir()]


def _dependency_texts(msg_context: object, srv_files: list[Path]) -> dict[str, str]:
    """Definitions of every message type the services use, by full type name.

    A ``.msg`` file found on the usual search paths wins. Debian ships the generated Python message
    packages but not their ``.msg`` files, so otherwise the definition is read back from the installed
    Python class (``_full_text``), which genpy generated from the same file.
    """
    import genmsg
    import genmsg.msg_loader

    pending: list[str] = []
    for srv_file in srv_files:
        spec = genmsg.msg_loader.load_srv_from_file(msg_context, str(srv_file), f"{_PACKAGE}/{srv_file.stem}")
        for part in (spec.request, spec.response):
            pending += [genmsg.msgs.resolve_type(genmsg.msgs.bare_msg_type(t), _PACKAGE) for t in part.types]
    texts: dict[str, str] = {}
    while pending:
        full_name = pending.pop()
        if genmsg.msgs.is_builtin(full_name) or full_name in texts:
            continue
        package, _, short_name = full_name.partition("/")
        text = None
        for directory in _msg_dirs(package):
            path = directory / f"{short_name}.msg"
            if path.is_file():
                text = path.read_text(encoding="utf-8")
                break
        if text is None:
            try:
                module = importlib.import_module(f"{package}.msg")
                text = _split_full_text(getattr(module, short_name)._full_text, full_name)[full_name]
            except (ImportError, AttributeError) as err:
                raise ServiceGenerationError(
                    f"costmap_learning.srv needs the message type {full_name}, but found neither "
                    f"{short_name}.msg under /usr/share/{package}/msg or ROS_PACKAGE_PATH nor the Python "
                    f"package {package}.msg ({err}). Install python3-{package.replace('_', '-')}."
                ) from err
        texts[full_name] = text
        spec = genmsg.msg_loader.load_msg_from_string(msg_context, text, full_name)
        pending += [genmsg.msgs.resolve_type(genmsg.msgs.bare_msg_type(t), package) for t in spec.types]
    return texts


def _srv_files() -> list[Path]:
    return [_SRV_DIR / f"{name}.srv" for name in _SERVICES]


def _generate(target: Path, dependencies: dict[str, str]) -> None:
    """Generate the service modules into *target*, atomically; a finished *target* is left alone."""
    import genmsg.msg_loader
    import genpy.generator
    from genmsg import MsgContext

    srv_files = _srv_files()
    msg_context = MsgContext.create_default()

    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}-", dir=target.parent))
    try:
        # Dependencies go into the context as strings, so the search path only has to cover our own package.
        for full_name, text in dependencies.items():
            spec = genmsg.msg_loader.load_msg_from_string(msg_context, text, full_name)
            msg_context.register(full_name, spec)
        search_path = {_PACKAGE: [str(_SRV_DIR)]}
        generator = genpy.generator.SrvGenerator()
        for srv_file in srv_files:
            generator.generate(msg_context, f"{_PACKAGE}/{srv_file.stem}", str(srv_file), str(staging), search_path)
        (staging / _COMPLETE_MARKER).write_text("\n".join(sorted(dependencies)) + "\n", encoding="utf-8")
        try:
            os.rename(staging, target)
        except OSError:
            # Another process finished first; its files are the same as ours.
            if not (target / _COMPLETE_MARKER).is_file():
                raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _cache_key(dependencies: dict[str, str]) -> str:
    digest = hashlib.sha256()
    for path in _srv_files():
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    for full_name in sorted(dependencies):
        digest.update(full_name.encode() + b"\0" + dependencies[full_name].encode() + b"\0")
    digest.update(_genpy_version().encode())
    digest.update(f"{sys.version_info.major}.{sys.version_info.minor}".encode())
    return digest.hexdigest()[:16]


def _generated_dir() -> Path:
    from genmsg import MsgContext

    dependencies = _dependency_texts(MsgContext.create_default(), _srv_files())
    key = _cache_key(dependencies)
    candidates = [_cache_root() / key]
    fallback = Path(tempfile.gettempdir()) / f"{_PACKAGE}-{os.getuid() if hasattr(os, 'getuid') else 0}"
    candidates.append(fallback / "genpy" / key)
    errors = []
    for target in candidates:
        if (target / _COMPLETE_MARKER).is_file():
            return target
        try:
            _generate(target, dependencies)
            return target
        except OSError as err:
            errors.append(f"{target}: {err}")
    raise ServiceGenerationError(
        "costmap_learning.srv could not write its generated service classes to any cache directory ("
        + "; ".join(errors)
        + "). Set COSTMAP_LEARNING_GENPY_CACHE to a writable directory."
    )


def _load() -> None:
    try:
        import genmsg  # noqa: F401
        import genpy  # noqa: F401
    except ImportError as err:
        raise ServiceGenerationError(
            f"costmap_learning.srv needs genpy and genmsg to generate its ROS service classes ({err}). "
            "Install Debian's python3-genpy and python3-geometry-msgs."
        ) from err
    directory = _generated_dir()
    if str(directory) not in __path__:
        __path__.append(str(directory))
    namespace = globals()
    for name in _SERVICES:
        module = importlib.import_module(f"{__name__}._{name}")
        for suffix in ("", "Request", "Response"):
            namespace[name + suffix] = getattr(module, name + suffix)


_load()
