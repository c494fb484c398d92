"""Progress bars of runs and campaigns: tqdm's notebook bar in Jupyter, its text bar elsewhere."""

from __future__ import annotations

import sys
from typing import Any


def progress_bar(**kwargs: Any) -> Any:
    """A ``tqdm`` bar (its keyword arguments): ``tqdm.auto``'s under a Jupyter kernel.

    ``tqdm.auto`` imports ``tqdm.asyncio``; the command line gets the plain text bar,
    on stderr.
    """
    if "ipykernel" in sys.modules:
        from tqdm.auto import tqdm
    else:
        from tqdm import tqdm
    return tqdm(**kwargs)
