"""Text helpers shared by the writers."""
from __future__ import annotations

import json

import numpy as np

from ..state import State

MOBILE_TYPE = 1      # atom type of a mobile grain in written files
IMMOBILE_TYPE = 2    # atom type of an immobile (wall) grain


def rows(*columns: np.ndarray) -> str:
    """Text rows of the given equal-length columns; floats in shortest round-trip form (repr)."""
    lists = [np.asarray(c).tolist() for c in columns]
    return "".join(" ".join(map(repr, row)) + "\n" for row in zip(*lists))


def grain_types(state: State) -> np.ndarray:
    """Atom type per grain: 1 mobile, 2 immobile."""
    return np.where(state.immobile, IMMOBILE_TYPE, MOBILE_TYPE)


def contact_label(contact: dict | None, brief: bool = False) -> str:
    """One line naming the contact law of the written grains (adem.Contact.to_dict(), its
    WadaParameters included unless ``brief``), or saying that none was recorded (None)."""
    if contact is None:
        return "contact law: not recorded"
    extra = {} if brief else {k: v for k, v in contact.items() if k not in ("normal", "friction")}
    return (f"contact law: normal = {contact['normal']}, friction = {contact['friction']}"
            + (f", {json.dumps(extra, sort_keys=True)}" if extra else ""))
