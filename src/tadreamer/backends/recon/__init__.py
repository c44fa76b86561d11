"""Reconstruction backends for the reconstruct stage (:class:`tadreamer.reconstruct.Reconstructor`).

``da3`` (Depth Anything 3), ``navdreamer`` (π³ + MoGe-2, the NavDreamer baseline) and ``sim``
(the simulator's imagination model; a simulation, labelled so). Registered in
:data:`tadreamer.backends.registry.REGISTRY` under the kind ``recon``;
:func:`open_reconstructor` builds one by name from the CLI's options. Modules are imported only
when asked for (torch stays unloaded).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tadreamer.reconstruct.protocols import Reconstructor

__all__ = ["open_reconstructor"]


def open_reconstructor(
    name: str,
    *,
    model: str | None = None,
    weights: str | Path | None = None,
    device: str = "auto",
    process_res: int = 504,
) -> Reconstructor:
    """The backend ``name`` with its weights loaded (through the backend registry,
    :func:`tadreamer.backends.registry.build_recon`). ``model`` and ``weights`` apply to the model
    backends (``model`` to da3 only); the sim backend takes neither."""
    from tadreamer.backends.registry import REGISTRY, build_recon

    spec = REGISTRY["recon"].get(name)
    options = None
    if spec is not None and "process_res" in {f.name for f in dataclasses.fields(spec.options)}:
        options = dataclasses.replace(spec.options(), process_res=process_res)
    return build_recon(name, model=model, weights=weights, device=device, options=options)
