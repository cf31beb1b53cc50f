"""Controller settings from a file: ``hiform run --gains FILE`` and the dotted keys of studies.

A gains file is TOML with one table per controller it configures; keys not given keep the
controller's defaults:

.. code-block:: toml

    [lqr-i]
    q_diag = [3, 4.5, 6000, 1080, 1080, 1080, 180, 180, 180, 0.5, 0.75, 1000, 15, 22.5, 30000]
    r_diag = [1, 1, 1, 1]
    prefilter_tau_s = 0.57          # the leader's z prefilter; false: none

    [smc-pd]
    c = [13.72, 4.0, 8.0, 0.5]      # surface slopes (T, Mx, My, Mz)
    beta = [0.1, 0.1, 0.1, 0.1]     # boundary layers
    k_factors = [45.8, 3, 3, 3]     # switching gains / Appendix A's lower bounds
    thrust_mode = "rate"            # and uhat_t_form, lead_mode, d_mode, sat_mode

    [smc-pd.levels.2]               # Table 9's row of level 2, updated (gain keys of
    z_P = 12.0                      # hiform.control.smc_pd.GAIN_SCHEMA)

Every setting has a dotted key (``lqr-i.q_diag``, ``smc-pd.k_factors``, ``smc-pd.levels.2.z_P``)
by which studies address it (:func:`flatten`). A formation file's per-level and per-drone
gains still apply on top of the controller's (SMC-PD).
"""

from __future__ import annotations

import numbers
import sys
from pathlib import Path
from typing import Any

from hiform.errors import ConfigError, shown

__all__ = ["SETTINGS_KEYS", "load_gains", "controller_from_settings", "flatten"]

SETTINGS_KEYS = {
    "lqr-i": ("q_diag", "r_diag", "prefilter_tau_s"),
    "smc-pd": ("c", "beta", "k_factors", "lead_zero", "lead_pole", "thrust_mode", "uhat_t_form",
               "lead_mode", "d_mode", "sat_mode", "levels"),
}
"""The keys of each controller's table in a gains file."""

_NUMBER_KEYS = ("prefilter_tau_s", "lead_zero", "lead_pole")
"""Keys whose value is one number (the others are vectors, tables or strings)."""


def load_gains(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read and check a gains file: ``{controller name: settings table}``.

    Raises :class:`~hiform.errors.ConfigError` in one line naming the file and the key for an
    unreadable or malformed file, an unknown controller table or an unknown key.
    """
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read gains file: {exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: not a valid TOML file: {exc}") from None
    for name, table in data.items():
        if name not in SETTINGS_KEYS:
            raise ConfigError(f"{p}: unknown controller table [{shown(name)[1:-1]}] (valid: "
                              f"{', '.join(SETTINGS_KEYS)})")
        if not isinstance(table, dict):
            raise ConfigError(f"{p}: {name}: expected a table, got {shown(table)}")
        for key in table:
            if key not in SETTINGS_KEYS[name]:
                raise ConfigError(f"{p}: {name}.{key}: unknown setting (valid: "
                                  f"{', '.join(SETTINGS_KEYS[name])})")
    return data


def controller_from_settings(name: str, table: dict[str, Any], *, where: str = "gains"):
    """The controller ``name`` designed with the settings ``table`` (a gains file's table).

    Examples
    --------
    >>> ctrl = controller_from_settings("smc-pd", {"k_factors": [40, 3, 3, 3], "levels": {2: {"z_P": 12.0}}})
    >>> ctrl.k_factors, ctrl.gains_for_level(2)["z_P"]
    ((40.0, 3.0, 3.0, 3.0), 12.0)
    """
    if name not in SETTINGS_KEYS:
        raise ConfigError(f"{where}: no settings for controller {shown(name)} (valid: "
                          f"{', '.join(SETTINGS_KEYS)})")
    kw: dict[str, Any] = {}
    for key, value in table.items():
        if key not in SETTINGS_KEYS[name]:
            raise ConfigError(f"{where}: {name}.{key}: unknown setting (valid: "
                              f"{', '.join(SETTINGS_KEYS[name])})")
        if key == "levels":
            continue
        if key == "prefilter_tau_s" and value is False:
            kw[key] = None
        elif key in ("q_diag", "r_diag"):
            kw[key] = _numbers(value, f"{where}: {name}.{key}")
        elif key in ("c", "beta", "k_factors"):
            kw[key] = tuple(float(v) for v in _numbers(value, f"{where}: {name}.{key}"))
        elif key in _NUMBER_KEYS:
            if isinstance(value, bool) or not isinstance(value, numbers.Real):  # "0.57" is text
                raise ConfigError(f"{where}: {name}.{key}: expected a number, got {shown(value)}")
            kw[key] = float(_numbers([value], f"{where}: {name}.{key}")[0])
        elif isinstance(value, str):
            kw[key] = value
        else:
            raise ConfigError(f"{where}: {name}.{key}: expected a string (one of the readings of "
                              f"hiform.control.smc_pd.SMC_OPTIONS), got {shown(value)}")
    try:
        return _designed(name, table, kw, where)
    except ConfigError as exc:  # the controller's own checks, named by the file and table
        text = str(exc)
        raise ConfigError(text if text.startswith(where) else f"{where}: {text}") from None


def _designed(name: str, table: dict[str, Any], kw: dict[str, Any], where: str):
    """The controller ``name`` of the checked keywords ``kw`` (and ``table``'s levels)."""
    import numpy as np

    if name == "lqr-i":
        from hiform.control.lqr_integral import LqrIntegral

        return LqrIntegral(**{k: np.asarray(v) if k.endswith("_diag") else v for k, v in kw.items()})
    from hiform.control.smc_pd import TABLE9_GAINS, SmcPd, validate_gains

    levels = {k: dict(v) for k, v in TABLE9_GAINS.items()}
    given = table.get("levels") or {}
    if not isinstance(given, dict):
        raise ConfigError(f"{where}: {name}.levels: expected tables [{name}.levels.N] of gains, got {shown(given)}")
    for level, gains in given.items():
        try:
            lv = int(level)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: {name}.levels.{shown(level)}: expected a level number") from None
        if lv < 1:
            raise ConfigError(f"{where}: {name}.levels.{lv}: levels start at 1")
        checked = validate_gains(gains, f"{where}: {name}.levels.{lv}")
        if any(k.startswith("K_") for k in checked):
            raise ConfigError(f"{where}: {name}.levels.{lv}: switching-gain factors are set for "
                              f"all levels by {name}.k_factors (a formation file sets them per drone)")
        base = dict(levels.get(lv) or levels[max(levels)])
        base.update(checked)
        levels[lv] = base
    return SmcPd(level_gains=levels, **kw)


def _numbers(value, where: str) -> list[float]:
    from hiform.errors import finite_float

    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{where}: expected a list of numbers, got {shown(value)}")
    out = []
    for v in value:
        f = None if isinstance(v, bool) or not isinstance(v, numbers.Real) else finite_float(v)  # "1" is text
        if f is None:
            raise ConfigError(f"{where}: expected finite numbers, got {shown(value)}")
        out.append(f)
    return out


def flatten(gains: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The settings of a gains file by dotted key (``smc-pd.levels.2.z_P`` -> 12.0), as studies
    address them.

    Examples
    --------
    >>> flatten({"smc-pd": {"c": [1, 2, 3, 4], "levels": {"2": {"z_P": 12.0}}}})
    {'smc-pd.c': [1, 2, 3, 4], 'smc-pd.levels.2.z_P': 12.0}
    """
    out: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            out[prefix] = value
    walk("", gains)
    return out
