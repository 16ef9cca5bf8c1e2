"""Chapter 5 buildings: the default OfficeMedium (two climates) and the thesis's Energym buildings."""

from __future__ import annotations

#: every building name :func:`make_building` knows
BUILDING_NAMES = ("office_mediterranean", "office_cold", "mixed_use", "offices", "seminar_centre")


def make_building(name: str, **kwargs):
    """``office_<climate>`` (Sinergym's OfficeMedium, from pip alone) or an Energym
    building (needs ``$THESISLIB_ENERGYM``); keyword arguments go to the building."""
    if name.startswith("office_"):
        from .office import OfficeBuilding

        kwargs.pop("energym_dir", None)
        return OfficeBuilding(name.removeprefix("office_"), **kwargs)
    from .energym import BUILDINGS, EnergymBuilding

    if name not in BUILDINGS:
        raise ValueError(f"unknown building {name!r}; choose from {BUILDING_NAMES}")
    return EnergymBuilding(name, **kwargs)
