"""The two method interfaces: a Lyapunov candidate (``EnergyFunction``) and a DS learner.

Both follow scikit-learn's estimator conventions (and inherit ``BaseEstimator`` for
``get_params``/``set_params``/``clone``): ``__init__`` only stores hyperparameters, all with
defaults; ``fit(demos)`` returns ``self`` and first validates the hyperparameters against the
declared ``_parameter_constraints`` (:mod:`dsbench.api.params`); fitted attributes end in ``_``;
``random_state`` is resolved inside ``fit``.

What a method guarantees is declared, not assumed: the instance property ``guarantees`` names
properties from :data:`GUARANTEES` that hold by construction for this instance's hyperparameters
(the class attribute ``default_guarantees`` is the claim at the defaults, used for listing); the
conformance suite (:mod:`dsbench.testing`) checks exactly those, and the stability audit counts
failures of methods that claim nothing.

Composition: a learner built on another plugin (its energy) takes it as an estimator-valued
hyperparameter named in ``default_components``, e.g. ``energy``. Its value is an instance, a
registered plugin name (resolved to a new instance by :meth:`Method.set_params`) or ``None`` (the
learner's default component). Nested hyperparameters use scikit-learn's ``<component>__<name>``
form in ``get_params(deep=True)``/``set_params``: ``set_params(energy__d_H=4)``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from sklearn.base import BaseEstimator, clone

from dsbench.api.params import InvalidParameterError, invalid_parameter, one_line

__all__ = ["GUARANTEES", "Method", "EnergyFunction", "DSLearner", "NotFittedError", "as_points"]

#: Properties a plugin may declare in ``guarantees``.
GUARANTEES: dict[str, str] = {
    "zero_at_goal": "V(0) = 0 and grad V(0) = 0",
    "positive_definite": "V(x) > 0 for every x != 0",
    "no_spurious_minimum": "grad V(x) != 0 for every x != 0 (the minimum at 0 is unique)",
    "radially_increasing": "V strictly increases along every ray from the origin",
    "equilibrium_at_goal": "f(0) = 0",
    "globally_stable": "every rollout reaches the goal (global asymptotic stability)",
}


class NotFittedError(RuntimeError):
    """A method was used before ``fit``."""


def as_points(X: Any, d: int | None = None, what: str = "X") -> np.ndarray:
    """Return ``X`` as a float array of shape (n, d); a single point (d,) becomes (1, d)."""
    X = np.asarray(X, dtype=float)
    if X.ndim == 1:
        X = X[None, :]
    if X.ndim != 2:
        raise ValueError(f"{what} must have shape (n, d) or (d,), got shape {X.shape}")
    if d is not None and X.shape[1] != d:
        raise ValueError(f"{what} has {X.shape[1]} columns but the model was fitted in {d}-D")
    return X


class Method(BaseEstimator):
    """Common base of every plugin.

    Class attributes a plugin sets:

    - ``name``: registry name (set by :func:`dsbench.api.registry.register`).
    - ``kind``: ``"energy"`` or ``"learner"``.
    - ``default_guarantees``: names from :data:`GUARANTEES` that hold by construction at the
      default hyperparameters; override the ``guarantees`` property when the claim depends on
      them. (A class attribute ``guarantees = frozenset(...)``, the older form, is read as
      ``default_guarantees``.)
    - ``_parameter_constraints``: the accepted values of every ``__init__`` parameter.
    - ``default_components``: estimator-valued parameters and a factory of each one's default
      (``{"energy": NEUMEnergy}``).
    - ``requires``: import names of optional dependencies; missing ones make it unavailable.
    - ``conformance_params``: small hyperparameters that keep the conformance suite fast
      (nested ``energy__name`` keys allowed).
    - ``deterministic``: False if a fixed ``random_state`` still does not fix the result.
    """

    name: ClassVar[str] = ""
    kind: ClassVar[str] = ""
    default_guarantees: ClassVar[frozenset[str]] = frozenset()
    requires: ClassVar[tuple[str, ...]] = ()
    conformance_params: ClassVar[dict[str, Any]] = {}
    deterministic: ClassVar[bool] = True
    _parameter_constraints: ClassVar[dict] = {}
    default_components: ClassVar[dict[str, Callable[[], Method]]] = {}

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        declared = cls.__dict__.get("guarantees")
        if declared is not None and not isinstance(declared, property):
            cls.default_guarantees = frozenset(declared)
            delattr(cls, "guarantees")  # the instance property below then reports it

    @property
    def guarantees(self) -> frozenset[str]:
        """What this instance's construction certifies (default: ``default_guarantees``)."""
        return frozenset(self.default_guarantees)

    def fit(self, demos) -> Method:  # pragma: no cover - interface
        raise NotImplementedError

    def _check_fitted(self) -> None:
        if not getattr(self, "dim_", None):
            raise NotFittedError(f"{type(self).__name__} is not fitted: call fit(demos) first")

    def fit_info(self) -> dict[str, Any]:
        """Solver diagnostics of the last fit (objective, iterations, time, ...)."""
        return dict(getattr(self, "fit_info_", {}) or {})

    # --- hyperparameter validation ------------------------------------------------------------
    def _check_params(self) -> None:
        """Rules one parameter's constraint cannot express (override; raise
        :func:`dsbench.api.params.invalid_parameter`)."""

    def _validate_hyperparameters(self) -> None:
        """Check every hyperparameter against ``_parameter_constraints`` and ``_check_params``,
        then each component's own (the first line of every ``fit``). Raises
        :class:`~dsbench.api.params.InvalidParameterError` (a ``ValueError``) with a one-line
        message naming the bad value and what would be valid."""
        try:
            self._validate_params()  # scikit-learn's check of _parameter_constraints
        except InvalidParameterError as e:
            raise InvalidParameterError(one_line(e)) from None
        self._check_params()
        for name in self.default_components:
            component = self._component(name)
            try:
                component._validate_hyperparameters()
            except InvalidParameterError as e:
                raise InvalidParameterError(one_line(f"{name}: {e}")) from None

    # --- components (estimator-valued hyperparameters) -----------------------------------------
    def _default_component(self, name: str) -> Method:
        return type(self).default_components[name]()

    def _resolve_value(self, name: str, value: Any) -> Any:
        """A component's value as an instance: None -> the default, a plugin name -> a new
        instance of that plugin (its kind checked against the default's), an instance -> itself."""
        if value is None:
            return self._default_component(name)
        if isinstance(value, str):
            from dsbench.api.registry import get_method  # the registry imports this module

            expected = self._default_component(name).kind
            try:
                value = get_method(value)
            except (KeyError, ValueError, RuntimeError) as e:
                raise invalid_parameter(name, type(self).__name__, f"the name of a registered {expected} "
                                        f"plugin or an instance ({one_line(e)})", value) from None
            if value.kind != expected:
                raise invalid_parameter(name, type(self).__name__,
                                        f"{'an' if expected[0] in 'aeiou' else 'a'} {expected} plugin "
                                        f"(not the {value.kind} {value.name!r})",
                                        value.name)
        return value

    def _component(self, name: str) -> Method:
        """Component ``name`` as an instance (not a copy: do not fit it; see :meth:`_new_component`)."""
        return self._resolve_value(name, getattr(self, name))

    def _new_component(self, name: str, random_state: Any) -> Method:
        """A new unfitted copy of component ``name`` for ``fit``; its ``random_state`` (if it has
        one) is set from the learner's, as scikit-learn's ensembles seed their base estimators,
        so one seed fixes the whole fit."""
        component = clone(self._component(name))
        if "random_state" in component.get_params(deep=False):
            component.set_params(random_state=random_state)
        return component

    def _component_guarantees(self, name: str) -> frozenset[str]:
        return frozenset(self._component(name).guarantees)

    def set_params(self, **params: Any) -> Method:
        """scikit-learn's ``set_params``; a component given as a plugin name becomes a new instance
        of that plugin, and ``<component>__<name>`` on a component that is still ``None`` first
        builds the default component."""
        comps = type(self).default_components
        for key, value in list(params.items()):
            if key in comps and isinstance(value, str):
                params[key] = self._resolve_value(key, value)
        nested = {k.partition("__")[0] for k in params if "__" in k}
        for key in nested & set(comps):
            if key not in params and not hasattr(getattr(self, key, None), "set_params"):
                setattr(self, key, self._resolve_value(key, getattr(self, key, None)))
            elif key in params and not hasattr(params[key], "set_params"):
                params[key] = self._resolve_value(key, params[key])
        return super().set_params(**params)


class EnergyFunction(Method):
    """A Lyapunov candidate V: ``energy(X) -> (n,)`` and ``grad(X) -> (n, d)``, batched."""

    kind: ClassVar[str] = "energy"

    def energy(self, X) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def grad(self, X) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def one_point_energy_and_grad(self) -> Callable[[np.ndarray], tuple[float, np.ndarray]] | None:
        """For the fitted energy, a callable x (d,) -> (V(x), grad V(x)) at ONE point, for the
        searches that evaluate one point at a time (the minimum search of the audit and of the
        conformance suite), or None (the default) to use the batched calls. An energy whose
        batched call has a large fixed cost overrides it; it must equal them to rounding (the
        conformance suite checks 1e-9 relative)."""
        return None


class DSLearner(Method):
    """A learned vector field ``velocity(X) -> (n, d)``, batched.

    The harness integrates it (:func:`dsbench.scoring.rollout`); a learner never rolls itself out.
    A learner built on an energy exposes it as ``energy_`` so E1/E2 are scored too.
    """

    kind: ClassVar[str] = "learner"

    def velocity(self, X) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def control_step(self, x) -> np.ndarray:
        """The velocity at ONE point ``x`` (d,) -> (d,), the call a control loop makes each period.

        Equal to ``velocity(x[None])[0]`` (the conformance suite checks it to 1e-9 relative for
        every learner). By default it is exactly that; a learner whose batched path is slow for a
        single point returns a faster evaluation of the same formulas from
        :meth:`_one_point_step`, built on the first call from the fitted attributes and kept in
        the instance (dropped when pickling, so a cached or shipped model rebuilds it)."""
        return self._control_step_path()(x)

    @property
    def has_own_control_step(self) -> bool:
        """Whether :meth:`control_step` is the learner's own one-point path rather than
        ``velocity`` on a (1, d) batch (builds the path; the learner must be fitted). The audit
        steps its last few running starts through such a path
        (:func:`dsbench.scoring.rollout.rollout`'s ``point_steps_up_to``)."""
        return self._control_step_path() != self._batched_step

    def _control_step_path(self) -> Callable[[np.ndarray], np.ndarray]:
        step = self.__dict__.get("_step")
        if step is None:
            self._check_fitted()
            step = self._one_point_step() or self._batched_step
            self.__dict__["_step"] = step
        return step

    def _batched_step(self, x) -> np.ndarray:
        return self.velocity(np.asarray(x, dtype=float).reshape(1, -1))[0]

    def _one_point_step(self) -> Callable[[np.ndarray], np.ndarray] | None:
        """A callable x (d,) -> velocity (d,) for the fitted instance, or None to use ``velocity``
        (override; it must equal ``velocity`` to rounding)."""
        return None

    def __getstate__(self):
        state = super().__getstate__()
        state.pop("_step", None)  # built from the fitted attributes on the next control_step
        return state

    def __setattr__(self, name: str, value: Any) -> None:
        if name.endswith("_") and not name.startswith("__"):
            self.__dict__.pop("_step", None)  # a (re)fit: the one-point step is stale
        super().__setattr__(name, value)

    @property
    def energy_function(self) -> EnergyFunction | None:
        """The fitted energy this learner certifies itself with, if any."""
        return getattr(self, "energy_", None)
