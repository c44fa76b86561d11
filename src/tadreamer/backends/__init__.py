"""Model backends behind the stages' Protocols, chosen by name from one table and imported lazily.

The table is :data:`tadreamer.backends.registry.REGISTRY` (name → class, options schema, simulated
or not, resources); ``BACKENDS[kind][name]`` is its ``"module:Class"`` view, and
:func:`backend_class` imports only the module asked for, so ``import tadreamer`` and
``tadreamer --help`` never load an SDK, torch or diffusers. Kinds: ``vlm``
(:class:`tadreamer.imagine.protocols.VisionLanguageModel`), ``video``
(:class:`tadreamer.imagine.protocols.VideoGenerator`), ``recon``
(:class:`tadreamer.reconstruct.protocols.Reconstructor`). Simulated backends say so in
everything they write.
"""

from __future__ import annotations

from typing import Any

from tadreamer.backends.registry import REGISTRY, backend_spec

__all__ = ["BACKENDS", "backend_class", "backend_names"]

BACKENDS: dict[str, dict[str, str]] = {
    kind: {name: spec.target for name, spec in table.items()} for kind, table in REGISTRY.items()
}


def backend_names(kind: str) -> list[str]:
    """The names registered for ``kind``, sorted (for --help and error messages)."""
    return sorted(REGISTRY.get(kind, {}))


def backend_class(kind: str, name: str) -> Any:
    """The class registered as ``name`` for ``kind``, imported now (ConfigError for unknown names)."""
    return backend_spec(kind, name, f"{kind} backend").load()
