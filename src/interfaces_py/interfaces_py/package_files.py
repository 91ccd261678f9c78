"""Where a package's configuration files are: its package data ``<package>/config/``.

Every configuration file belongs to the package that reads it (``irlps_hardware.yaml`` to
``irlps_receivers``, each node's parameter file to its node's package, system files, scenarios
and the Foxglove layout to ``beams_system``). The files live in ``src/<package>/<package>/config/``
and are installed twice by each ``setup.py``: as package data (found here, through
``importlib.resources``, the same way in an editable install and from a wheel) and as ament share
data ``share/<package>/config/`` (for ROS tools; nothing here reads that copy). The repository's
``config/`` holds one symlink per file into these folders, for short command lines.

Relative paths in a system file (``scenario:``, ``params_files:``) are resolved by
:func:`find_config`: beside the system file first, then in the owning package's ``config/``.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

from .errors import ConfigError

CONFIG_DIR = 'config'


def config_dir(package: str) -> Path:
    """The ``config/`` folder of installed ``package`` (a directory on the file system: the files
    are handed to node processes by path); ConfigError when the package is not installed."""
    try:
        root = importlib.resources.files(package)
    except (ModuleNotFoundError, ValueError, TypeError):
        raise ConfigError(f'package {package!r} is not installed (no config files for it)') \
            from None
    folder = root / CONFIG_DIR
    if not isinstance(folder, Path):
        raise ConfigError(f'package {package!r} is not installed as files ({folder!r}): '
                          f'install it from a wheel or editable, not zipped')
    return folder


def config_file(package: str, name: str) -> Path:
    """``<package>/config/<name>``: a configuration file shipped with ``package`` (which need not
    exist: callers test ``is_file()`` or report it missing)."""
    return config_dir(package) / name


def find_config(name: str | Path, base: Path | None, package: str | None) -> tuple[Path, list[Path]]:
    """Resolve a configuration file named in another file (the rule of system files).

    An absolute ``name`` is itself. A relative one is looked up beside the referring file
    (``base``, its folder), then in ``package``'s ``config/``. Returns the first existing
    candidate (or the first candidate when none exists) and every candidate tried, so a caller
    can say where it looked."""
    name = Path(name)
    if name.is_absolute():
        return name, [name]
    tried = []
    if base is not None:
        tried.append(absolute(base / name))
    if package is not None:
        try:
            tried.append(config_file(package, str(name)))
        except ConfigError:
            pass
    for candidate in tried:
        if candidate.is_file():
            return candidate, tried
    return (tried[0] if tried else name), tried


def absolute(path: str | Path) -> Path:
    """An absolute, normalised path that keeps symlinks as given (``config/x.yaml`` stays
    ``config/x.yaml``, not the package file it points to): what a user gave is what they see."""
    import os

    return Path(os.path.abspath(path))
