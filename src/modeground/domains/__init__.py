"""The domains modeground knows by name: the three it ships, and any you register.

A domain is a :class:`modeground.domain.Domain` subclass in a folder (or module) of its
own. Registering it is one line: ``register("mine", MyDomain)`` in Python, after which
:func:`get` finds it in that process; or, for ``modeground run domain mine``, an entry
point of your package in the group ``modeground.domains``
(``[project.entry-points."modeground.domains"] mine = "mypackage.domain:MyDomain"``).
``get`` also takes an import path, ``module:MyDomain``, with no registration at all; the
current folder is searched for the module.
"""

from __future__ import annotations

import importlib
import os
import sys
from importlib.metadata import entry_points
from typing import Callable

from modeground.errors import InputError

_FACTORIES: dict[str, Callable | str] = {
    "nav": "modeground.domains.nav.domain:NavDomain",
    "robosuite": "modeground.domains.robosuite.domain:RobosuiteDomain",
    "metaworld": "modeground.domains.metaworld.domain:MetaWorldDomain",
}


def register(name: str, factory: Callable) -> None:
    """Makes ``factory`` (a Domain subclass, or a function returning a domain) known as ``name``."""
    _FACTORIES[name] = factory


def names() -> tuple[str, ...]:
    """Every name :func:`get` knows: the shipped domains, registered ones and entry points."""
    return tuple(dict.fromkeys([*_FACTORIES, *(e.name for e in entry_points(group="modeground.domains"))]))


def get(name: str) -> Callable:
    """The factory registered as ``name`` (or an entry point of that name), or the object an
    import path ``module:attribute`` names."""
    plugins = {e.name: e.value for e in entry_points(group="modeground.domains")}
    factory = _FACTORIES.get(name, plugins.get(name, name))
    if callable(factory):
        return factory
    module, _, attribute = factory.partition(":")
    if not attribute:
        raise InputError(f"unknown domain {name!r}; expected one of {', '.join(names())} or an import path "
                         "'module:DomainClass'")
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        return getattr(importlib.import_module(module), attribute)
    except (ImportError, AttributeError) as err:
        raise InputError(f"cannot import the domain {factory!r} ({err})") from None
