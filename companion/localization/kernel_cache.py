"""The compiled kernels' on-disk caches, kept in step with the kernels' sources.

numba's ``cache=True`` checks only the file that defines a jitted function: a change in a
function or a constant it uses from another module (``ml_channel.sandwich`` uses
``ml_channel.correlogram``'s ``DC_SAFETY_FACTOR`` and kernels) leaves the cached machine code
stale, silently. Found 2026-12-25: a changed ``DC_SAFETY_FACTOR`` was ignored until the cache
was deleted by hand; an upgrade that changes one such module would do the same to a user. So
the package's caches, its subpackages' included, are dropped whenever any of its sources
changes: a digest of the sources is kept beside them (:func:`refresh_kernel_caches`, run when
this module is imported, which :mod:`companion.localization` does; about a millisecond). The
kernels load their caches when first called, never at import, so the order of the package's
imports does not matter.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

DIGEST_NAME = "kernel-sources.sha256"
"""The file in ``__pycache__`` that holds the digest of the sources the caches were made from."""


def refresh_kernel_caches(package_dir: Path) -> bool:
    """Delete the numba caches (``__pycache__/*.nbi``, ``*.nbc``) of ``package_dir`` and its
    subpackages if any of their ``*.py`` sources changed since they were made; True if they
    were deleted. A read-only install is left as it is (numba then caches elsewhere, or not at
    all)."""
    digest = hashlib.sha256()
    for source in sorted(package_dir.rglob("*.py")):
        digest.update(source.relative_to(package_dir).as_posix().encode())
        digest.update(source.read_bytes())
    cache = package_dir / "__pycache__"
    stamp = cache / DIGEST_NAME
    try:
        if stamp.read_text(encoding="ascii") == digest.hexdigest():
            return False
    except OSError:
        pass
    try:
        for compiled in [*package_dir.rglob("__pycache__/*.nbi"),
                         *package_dir.rglob("__pycache__/*.nbc")]:
            compiled.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest(), encoding="ascii")
    except OSError:
        return False
    return True


refresh_kernel_caches(Path(__file__).parent)
