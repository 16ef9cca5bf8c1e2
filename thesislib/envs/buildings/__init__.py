"""Chapter 5 buildings: the default OfficeMedium (two climates) and the thesis's Energym buildings."""

from __future__ import annotations

import os
from collections.abc import Iterable

#: every building name :func:`make_building` knows
BUILDING_NAMES = ("office_mediterranean", "office_cold", "mixed_use", "offices", "seminar_centre")


def make_building(name: str, **kwargs):
    """``office_<climate>`` (Sinergym's OfficeMedium, from pip alone) or an Energym
    building (its files ship with the package; ``energym_dir=`` or ``$THESISLIB_ENERGYM``
    points at another copy); keyword arguments go to the building. Buildings are context
    managers: ``with make_building(...) as b:`` stops EnergyPlus and removes a temporary
    work folder however the block ends."""
    if name.startswith("office_"):
        from .office import OfficeBuilding

        kwargs.pop("energym_dir", None)
        return OfficeBuilding(name.removeprefix("office_"), **kwargs)
    from .energym import BUILDINGS, EnergymBuilding

    if name not in BUILDINGS:
        raise ValueError(f"unknown building {name!r}; choose from {BUILDING_NAMES}")
    return EnergymBuilding(name, **kwargs)


def check_buildings(names: Iterable[str], energym_dir: str | os.PathLike | None = None) -> list[str]:
    """``names`` as a list, after checking that each is a known building and that the
    files of each Energym building are in the folder in use (:func:`.energym.building_files`):
    a missing building is an error before any run starts, never a building left out."""
    names = list(names)
    if not names:
        raise ValueError(f"no buildings asked for; choose from {BUILDING_NAMES}")
    unknown = [n for n in names if n not in BUILDING_NAMES]
    if unknown:
        raise ValueError(f"unknown building(s) {unknown}; choose from {BUILDING_NAMES}")
    if len(set(names)) != len(names):
        raise ValueError(f"buildings listed twice: {names}")
    from .energym import BUILDINGS, building_files

    for name in names:
        if name in BUILDINGS:
            building_files(name, energym_dir)
    return names
