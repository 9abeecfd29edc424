"""The install hint of a missing extra names how flfalcon was installed, not a package index."""

from __future__ import annotations

import pytest

from flfalcon import install
from flfalcon.install import extra_install_hint


def checkout(tmp_path):
    root = tmp_path / "flfalcon-src"
    (root / "src" / "flfalcon").mkdir(parents=True)
    (root / "pyproject.toml").write_text('[project]\nname = "flfalcon"\n')
    package_file = root / "src" / "flfalcon" / "__init__.py"
    package_file.write_text("")
    return root, package_file


def direct_url(monkeypatch, data):
    monkeypatch.setattr(install, "_direct_url", lambda: data)


def test_a_source_checkout_on_the_path(tmp_path, monkeypatch):
    root, package_file = checkout(tmp_path)
    direct_url(monkeypatch, None)
    assert extra_install_hint("sb3", package_file) == f'pip install "{root}[sb3]"'


def test_an_editable_install_of_the_checkout(tmp_path, monkeypatch):
    root, package_file = checkout(tmp_path)
    direct_url(monkeypatch, {"url": root.as_uri(), "dir_info": {"editable": True}})
    assert extra_install_hint("sb3", package_file) == f'pip install -e "{root}[sb3]"'


def test_a_copy_installed_from_a_checkout(tmp_path, monkeypatch):
    root, _ = checkout(tmp_path)
    site = tmp_path / "lib" / "site-packages" / "flfalcon"
    site.mkdir(parents=True)
    direct_url(monkeypatch, {"url": root.as_uri(), "dir_info": {}})
    assert extra_install_hint("ray", site / "__init__.py") == f'pip install "{root}[ray]"'


def test_a_wheel_by_url_and_an_index(tmp_path, monkeypatch):
    site = tmp_path / "lib" / "site-packages" / "flfalcon"
    site.mkdir(parents=True)
    url = "https://example.org/flfalcon-0.2.0-py3-none-any.whl"
    direct_url(monkeypatch, {"url": url, "archive_info": {}})
    assert extra_install_hint("sb3", site / "__init__.py") == f'pip install "flfalcon[sb3] @ {url}"'
    direct_url(monkeypatch, None)
    assert extra_install_hint("sb3", site / "__init__.py") == 'pip install "flfalcon[sb3]"'


def test_the_running_package_is_this_checkout():
    from pathlib import Path

    import flfalcon

    root = Path(flfalcon.__file__).resolve().parents[2]
    if not (root / "pyproject.toml").exists():
        pytest.skip("flfalcon runs from an installed copy, not a checkout")
    assert f'"{root}[sb3]"' in extra_install_hint("sb3")
