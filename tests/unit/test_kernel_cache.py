"""The numba caches are dropped when any source of the package changes, and only then."""

from __future__ import annotations

from pathlib import Path

from companion.localization.kernel_cache import DIGEST_NAME, refresh_kernel_caches


def _cached(package: Path, name: str) -> Path:
    path = package / "__pycache__" / name
    path.write_bytes(b"machine code")
    return path


def test_a_change_to_any_source_drops_every_cache(tmp_path: Path) -> None:
    (tmp_path / "kernel.py").write_text("FACTOR = 1.5\n")
    (tmp_path / "caller.py").write_text("from kernel import FACTOR\n")
    assert refresh_kernel_caches(tmp_path)  # no digest yet: nothing vouches for the caches
    assert (tmp_path / "__pycache__" / DIGEST_NAME).exists()
    index = _cached(tmp_path, "caller.f-3.py311.nbi")
    code = _cached(tmp_path, "caller.f-3.py311.1.nbc")
    other = _cached(tmp_path, "caller.cpython-311.pyc")
    assert not refresh_kernel_caches(tmp_path)  # unchanged sources: the caches stay
    assert (index.exists(), code.exists()) == (True, True)
    (tmp_path / "kernel.py").write_text("FACTOR = 1.0\n")  # the caller's file is untouched
    assert refresh_kernel_caches(tmp_path)
    assert (index.exists(), code.exists()) == (False, False)
    assert other.exists()  # Python's own bytecode is not numba's to drop
    assert not refresh_kernel_caches(tmp_path)


def test_a_subpackage_is_watched_with_its_parent(tmp_path: Path) -> None:
    """A kernel moved into a subpackage (ml_channel/) keeps the rule: its change drops the
    parent's caches and its own, and a change beside it drops its caches too."""
    sub = tmp_path / "ml_channel"
    sub.mkdir()
    (tmp_path / "ml_kernel.py").write_text("MIN = 1.0\n")
    (sub / "kernel.py").write_text("from ml_kernel import MIN\n")
    assert refresh_kernel_caches(tmp_path)
    (sub / "__pycache__").mkdir()
    parent_code = _cached(tmp_path, "ml_kernel.f-3.py311.nbi")
    sub_code = _cached(sub, "kernel.f-3.py311.nbi")
    assert not refresh_kernel_caches(tmp_path)
    (tmp_path / "ml_kernel.py").write_text("MIN = 2.0\n")
    assert refresh_kernel_caches(tmp_path)
    assert (parent_code.exists(), sub_code.exists()) == (False, False)
    sub_code = _cached(sub, "kernel.f-3.py311.nbi")
    (sub / "kernel.py").write_text("from ml_kernel import MIN  # changed\n")
    assert refresh_kernel_caches(tmp_path)
    assert not sub_code.exists()


def test_the_package_digest_is_current_after_import() -> None:
    import companion.localization as localization

    package = Path(localization.__file__).parent
    assert not refresh_kernel_caches(package)
