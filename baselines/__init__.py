"""Baseline controllers of the benchmark and the policy registry (docs/API.md, "Policies").

``baselines.make(name, env, **kwargs)`` builds any policy the benchmark serves by name;
:data:`KNOWN` lists all names, :func:`available` those implemented now.  Classical
baselines: :class:`baselines.pid.PID`, :class:`baselines.lqr.LQR` (imported lazily).
"""

from .registry import KNOWN, REGISTRY, available, check_policy, is_import_path, make, registry_entry, resolve

__all__ = ["KNOWN", "REGISTRY", "available", "check_policy", "is_import_path", "make", "registry_entry", "resolve"]
