"""Networked control as data: link settings, faults, the keyed random draws (see
:mod:`hiform.network.settings` for the model and its rules)."""

from hiform.network.keyed import keyed_uniform
from hiform.network.settings import (DEFAULT_TIMEOUT_S, FAULT_KINDS, POLICIES, Fault, GilbertElliott,
                                     LinkSettings, Network, network_from_table, parse_burst,
                                     parse_fault)

__all__ = ["keyed_uniform", "DEFAULT_TIMEOUT_S", "FAULT_KINDS", "POLICIES", "Fault", "GilbertElliott",
           "LinkSettings", "Network", "network_from_table", "parse_burst", "parse_fault"]
