"""Progress bars on stderr (tqdm)."""

from __future__ import annotations


def progress(iterable=None, *, total=None, enabled: bool = True, description: str = "", unit="it"):
    """A tqdm progress bar on stderr over `iterable` (or updated by hand up to `total`);
    with `enabled` false it shows nothing, and `update`/`close` still work."""
    import sys

    from tqdm.auto import tqdm

    return tqdm(
        iterable,
        total=total,
        desc=description,
        unit=unit,
        file=sys.stderr,
        smoothing=0.1,
        disable=not enabled,
    )
