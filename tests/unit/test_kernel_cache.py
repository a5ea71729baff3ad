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


def test_the_package_digest_is_current_after_import() -> None:
    import companion.localization as localization

    package = Path(localization.__file__).parent
    assert not refresh_kernel_caches(package)
