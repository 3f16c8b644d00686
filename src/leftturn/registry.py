"""Registries: strategies, follower models, metrics, sweep dimensions and studies are
looked up by name here.

This module names no entry of its own: the built-ins are entry points of leftturn's own
package (``pyproject.toml``), found and imported the way any plug-in's are, only when used
(nothing happens on import). A package adds its own through an entry point in the groups
``leftturn.strategies``, ``leftturn.followers``, ``leftturn.metrics``,
``leftturn.sweep_dimensions`` and ``leftturn.studies``, or a script calls ``register``
before it runs episodes. An unknown name is refused with the known ones.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Generic, TypeVar

from leftturn.errors import InputError

T = TypeVar("T")


class Registry(Generic[T]):
    """Names -> entries of one kind.

    Parameters
    ----------
    kind
        What an entry is, for messages (``"strategy"``).
    group
        The entry-point group other packages register under.
    builtins
        Entries as ``"module:attribute"`` paths, imported on first use, besides the
        group's entry points (leftturn's own registries have none: theirs are entry points).
    """

    def __init__(self, kind: str, group: str, builtins: dict[str, str] | None = None) -> None:
        self.kind = kind
        self.group = group
        self._paths: dict[str, str] = dict(builtins or {})
        self._loaded: dict[str, T] = {}
        self._scanned = False

    def register(self, name: str, entry: T | None = None, **options: Any):
        """Register ``entry`` under ``name`` (or decorate: ``@registry.register("x")``).
        ``options`` are passed to the registry's wrapper (see :data:`strategies`)."""

        def add(obj: T) -> T:
            if not name or not isinstance(name, str):
                raise InputError(f"{self.kind}: a name must be a non-empty string")
            self._loaded[name] = self._wrap(obj, options)
            self._paths.pop(name, None)
            return obj

        return add if entry is None else add(entry)

    def _wrap(self, obj: Any, options: dict[str, Any]) -> T:
        return obj

    def _scan(self) -> None:
        if self._scanned:
            return
        self._scanned = True
        for ep in entry_points(group=self.group):
            if ep.name not in self._loaded:
                self._paths.setdefault(ep.name, ep.value)

    def names(self) -> tuple[str, ...]:
        self._scan()
        return tuple(dict.fromkeys([*self._paths, *self._loaded]))

    def __contains__(self, name: object) -> bool:
        return name in self.names()

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def check(self, name: str, field: str | None = None) -> None:
        """Refuse an unknown name, listing the known ones."""
        if name not in self.names():
            raise InputError(
                f"{field or self.kind}: unknown {name!r}; allowed: {', '.join(self.names())}"
            )

    def get(self, name: str) -> T:
        self.check(name)
        if name not in self._loaded:
            path = self._paths[name]
            module, _, attr = path.partition(":")
            try:
                obj: Any = importlib.import_module(module)
                for part in attr.split("."):
                    obj = getattr(obj, part)
            except Exception as err:  # a plug-in that does not load: one line, not a trace
                raise InputError(
                    f"{self.kind} {name!r}: cannot be loaded from {path} "
                    f"({type(err).__name__}: {err}); fix or uninstall the package that "
                    "registers it"
                ) from None
            self._loaded[name] = self._wrap(obj, {})
        return self._loaded[name]


@dataclass(frozen=True)
class Strategy:
    """How a strategy drives the leader.

    ``controller(ctx)`` builds the controller of one episode from a
    :class:`~leftturn.experiment.agents.StrategyContext`; it has ``act(obs) -> float``
    (the speed command, m/s) and ``summary() -> dict``. ``observation`` says what it sees:
    ``"av"`` (GPS, front camera, its signal: :class:`~leftturn.control.base_av.AVObservation`)
    or ``"cav"`` (also the rear camera and V2I:
    :class:`~leftturn.control.situation_aware.CAVObservation`). ``controller`` None: SUMO
    drives the leader. ``color``: how the reports draw it (a matplotlib colour; None: one
    of their own, the same for the same name); ``label``: how their legends name it (None:
    its registered name). ``params``: the pydantic model of its own
    parameters, given in a scenario's ``[strategy.<name>]`` section and handed to it
    validated as ``ctx.params`` (None: it takes none).
    """

    controller: Callable[[Any], Any] | None
    observation: str = "av"
    color: str | None = None
    params: type | None = None
    label: str | None = None


class StrategyRegistry(Registry[Strategy]):
    def _wrap(self, obj: Any, options: dict[str, Any]) -> Strategy:
        if isinstance(obj, Strategy):
            return obj
        observation = options.get("observation", "av")
        if not isinstance(observation, str):
            raise InputError(f"strategy observation: {observation!r} is not a name")
        params = options.get("params")
        if params is not None and not callable(getattr(params, "model_validate", None)):
            raise InputError(f"strategy params: {params!r} is not a pydantic model")
        return Strategy(obj, observation, options.get("color"), params, options.get("label"))


strategies = StrategyRegistry("strategy", "leftturn.strategies")
"""Leader strategies: ``strategies.register("name", ControllerClass)``."""

followers: Registry[Callable[[Any], Any]] = Registry("follower", "leftturn.followers")
"""Follower models: ``factory(spec) -> driver`` (``accel(obs) -> m/s^2``), or None for
SUMO's own driver."""

episode_metrics: Registry[Callable[[Any], dict[str, Any]]] = Registry("metric", "leftturn.metrics")
"""Extra per-episode metrics: ``fn(episode) -> {name: value}``, merged into the summary
(``episode``: :class:`~leftturn.experiment.episode.EpisodeData`)."""

sweep_dimensions: Registry[Any] = Registry("sweep dimension", "leftturn.sweep_dimensions")
"""More axes of a sweep (:class:`~leftturn.config.SweepDimension`), by their TOML name."""

named_studies: Registry[Any] = Registry("study", "leftturn.studies")
"""The studies of ``leftturn study NAME`` (:class:`~leftturn.experiment.studies.NamedStudy`)."""
