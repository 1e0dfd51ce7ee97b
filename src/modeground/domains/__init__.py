"""The domains modeground knows by name: the two it ships, and any you register.

A domain is a :class:`modeground.domain.Domain` subclass in a folder (or module) of its
own; registering it is one line, ``register("mine", MyDomain)``, after which
``modeground run domain mine`` and :func:`get` find it. ``modeground run domain`` also takes
an import path, ``package.module:MyDomain``, with no registration at all.
"""

from __future__ import annotations

import importlib
from typing import Callable

from modeground.errors import InputError

_FACTORIES: dict[str, Callable | str] = {
    "nav": "modeground.domains.nav.domain:NavDomain",
    "robosuite": "modeground.domains.robosuite.domain:RobosuiteDomain",
}


def register(name: str, factory: Callable) -> None:
    """Makes ``factory`` (a Domain subclass, or a function returning a domain) known as ``name``."""
    _FACTORIES[name] = factory


def names() -> tuple[str, ...]:
    return tuple(_FACTORIES)


def get(name: str) -> Callable:
    """The factory registered as ``name``, or the object an import path ``module:attribute`` names."""
    factory = _FACTORIES.get(name, name)
    if callable(factory):
        return factory
    module, _, attribute = factory.partition(":")
    if not attribute:
        raise InputError(f"unknown domain {name!r}; expected one of {', '.join(_FACTORIES)} or an import path "
                         "'package.module:DomainClass'")
    try:
        return getattr(importlib.import_module(module), attribute)
    except (ImportError, AttributeError) as err:
        raise InputError(f"cannot import the domain {factory!r} ({err})") from None
