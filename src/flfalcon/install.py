"""How to add an extra to this flfalcon, the way it was installed: the hint an error gives.

flfalcon is installed from its source checkout (``pip install .``, or ``pip install -e .``), so
``pip install 'flfalcon[sb3]'`` would ask a package index for a package it may not hold. The
hint names the checkout instead, when the running package comes from one.
"""

from __future__ import annotations

import json
from importlib import metadata
from pathlib import Path
from urllib.parse import unquote, urlparse

__all__ = ["extra_install_hint"]


def _checkout_of(package_file: Path) -> Path | None:
    """The source checkout the package file lies in (``ROOT/src/flfalcon/...``), if any."""
    root = package_file.resolve().parents[2]
    try:
        text = (root / "pyproject.toml").read_text(encoding="utf-8")
    except OSError:
        return None
    return root if 'name = "flfalcon"' in text else None


def _direct_url() -> dict | None:
    """The installed distribution's ``direct_url.json`` (PEP 610), or None (an index, or not
    installed at all)."""
    try:
        text = metadata.distribution("flfalcon").read_text("direct_url.json")
    except metadata.PackageNotFoundError:
        return None
    try:
        return json.loads(text) if text else None
    except json.JSONDecodeError:
        return None


def extra_install_hint(extra: str, package_file: str | Path | None = None) -> str:
    """The command that adds ``extra`` (``"sb3"``, ``"ray"``...) to the running flfalcon.

    Parameters
    ----------
    extra : str
        An optional-dependency group of ``pyproject.toml``.
    package_file : str or os.PathLike, optional
        ``flfalcon/__init__.py`` of the running package (found by import when not given).

    Returns
    -------
    str
        ``pip install "ROOT[extra]"`` (``-e`` for an editable install) when the package runs
        from a source checkout at ROOT; ``pip install "flfalcon[extra] @ URL"`` for an install
        from another URL; ``pip install "flfalcon[extra]"`` otherwise (a package index).
    """
    if package_file is None:
        # This module sits beside the package's __init__.py (importing the package here would
        # make an import cycle: the package imports the agents, which import this).
        package_file = Path(__file__).with_name("__init__.py")
    root = _checkout_of(Path(package_file))
    direct = _direct_url() or {}
    url = direct.get("url", "")
    installed_from = (
        Path(unquote(urlparse(url).path)).resolve() if url.startswith("file:") else None
    )
    editable = bool(direct.get("dir_info", {}).get("editable", False))
    if root is not None:  # running from a checkout (editable, or on PYTHONPATH)
        same = installed_from == root and editable
        return f'pip install {"-e " if same else ""}"{root}[{extra}]"'
    if installed_from is not None and "dir_info" in direct:  # pip install DIR, copied
        return f'pip install {"-e " if editable else ""}"{installed_from}[{extra}]"'
    if url:  # a wheel or an archive by URL or path, or a VCS checkout
        return f'pip install "flfalcon[{extra}] @ {url}"'
    return f'pip install "flfalcon[{extra}]"'
