"""sensorimotor for Python: the agent's wire types (`wire`) and live subscribers (`agent`).

Needs the `iceoryx2` package of the version the agent uses (0.10.0): `pip install iceoryx2==0.10.0`.
"""

from . import wire
from .agent import Agent, contacts_as_arrays

__all__ = ["Agent", "contacts_as_arrays", "wire"]
