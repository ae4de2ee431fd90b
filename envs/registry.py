"""The human drivers by name, and driver specs (``"sumo:model=IDM:sigma=0.5"``) parsed once.

The registry sits above the driver modules: :mod:`.drivers` holds the drivers that keep the
prediction sets, :mod:`.sumo` and :mod:`.replay` the ones that leave them, and each imports only
:mod:`.drivers`.  SUMO and commonroad-io themselves are imported only when such a driver is built,
so the registry works without the ``[sumo]`` and ``[replay]`` extras.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from dfmpc.core.config import from_mapping
from dfmpc.core.errors import ConfigError, ValidationError

from .drivers import (
    AdversarialDriver,
    Driver,
    IDMDriver,
    PaperADriver,
    PaperBDriver,
    UniformDriver,
    VertexDriver,
)
from .replay import ReplayDriver
from .sumo import SumoDriver

__all__ = ["DRIVERS", "DriverSpec", "make_driver", "parse_driver_spec"]

#: Every driver by its ``name``; the first six keep the standing assumption (``v in V``, ``o in O(t)``).
DRIVERS: dict[str, type[Driver]] = {
    cls.name: cls
    for cls in (
        UniformDriver,
        PaperADriver,
        PaperBDriver,
        VertexDriver,
        IDMDriver,
        AdversarialDriver,
        SumoDriver,
        ReplayDriver,
    )
}


@dataclass(frozen=True)
class DriverSpec:
    """A driver and its options, validated once: ``DriverSpec.parse("sumo:model=IDM:sigma=0.5")``.

    ``str(spec)`` gives back the text it was parsed from, which is how records and tables name the
    driver; :meth:`make` builds a fresh driver.
    """

    name: str
    options: tuple[tuple[str, Any], ...] = ()
    #: the text it was parsed from, as given (records and tables name the driver by it)
    text: str = field(default="", compare=False)

    @classmethod
    def parse(cls, text: str | DriverSpec, field: str = "driver") -> DriverSpec:
        """``"name"`` or ``"name:key=value:..."``; values are read as YAML scalars (numbers, booleans,
        strings).  The name and the options are validated: a :class:`ValidationError` names ``field``,
        a :class:`ConfigError` ``driver_options.<key>``."""
        import yaml

        if isinstance(text, DriverSpec):
            return text
        if not isinstance(text, str) or not text.strip():
            raise ValidationError(field, "a driver name, optionally with :key=value options", text)
        name, *parts = [p.strip() for p in text.strip().split(":")]
        if name not in DRIVERS:
            raise ValidationError(field, f"one of {sorted(DRIVERS)} (optionally with :key=value options)", text)
        options: dict[str, Any] = {}
        for part in parts:
            key, sep, value = part.partition("=")
            if not sep or not key.strip():
                raise ValidationError(
                    field, "options written as :key=value after the driver name", text, f"at {part!r}"
                )
            options[key.strip()] = yaml.safe_load(value) if value.strip() else ""
        spec = cls(name, tuple(options.items()), text)
        spec.make()  # validates the options
        return spec

    @property
    def kwargs(self) -> dict[str, Any]:
        return dict(self.options)

    def make(self) -> Driver:
        return make_driver(self.name, **self.kwargs)

    def __str__(self) -> str:
        return self.text or ":".join([self.name, *(f"{k}={v}" for k, v in self.options)])


def parse_driver_spec(text: str, field: str = "driver") -> tuple[str, dict[str, Any]]:
    """``(name, options)`` of a driver spec (:meth:`DriverSpec.parse`)."""
    spec = DriverSpec.parse(text, field)
    return spec.name, spec.kwargs


def make_driver(name: str, **options: Any) -> Driver:
    """Build the driver ``name`` (a key of :data:`DRIVERS`) with keyword options.

    Unknown names raise :class:`ValidationError` for the field ``driver``; unknown or mistyped
    options raise :class:`ConfigError` naming ``driver_options.<key>``.
    """
    cls = DRIVERS.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ValidationError("driver", f"one of {sorted(DRIVERS)}", name)
    if not options:
        return cls()
    if not dataclasses.fields(cls.Options):
        raise ConfigError(
            f"driver_options.{next(iter(options))}",
            f"no options (driver {name!r} takes none)",
            next(iter(options)),
            "unknown key",
        )
    return cls(from_mapping(cls.Options, options, prefix="driver_options"))
