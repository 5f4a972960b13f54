"""One system's card (``system_card``): the game, its parameters with defaults, presets, the objectives it
can pose and the hooks it declares."""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Mapping, Sequence

from madr.files import json_text

# what each hook is for, by the library functions that read it; ``SystemCard.to_markdown(uses=...)`` may name
# other readers (a command line's)
USES = {"evaluation_slice": "the BRT comparison's states", "brt_panels": "madr.plots.plot_brt",
        "initial_states": "madr.evaluate.matchup.initial_states",
        "evaluation_subsets": "safety rates by subset, refine's failures by region", "task": "madr.tasks.task_for",
        "parameters": "make_system(NAME, **params)"}


@dataclass(frozen=True)
class SystemCard:
    """``description`` (``System.describe``), the state's names, the sampling box (rounded to 4 places),
    ``parameters`` (``name=default`` or ``name``), presets, the objectives it can pose, whether it has a
    target g, and ``hooks``: (hook, detail) for each it declares, in a fixed order."""

    name: str
    description: str
    state_names: tuple[str, ...]
    box_lo: list
    box_hi: list
    parameters: tuple[str, ...]
    presets: tuple[str, ...]
    objectives: tuple[str, ...]
    has_target: bool
    hooks: tuple[tuple[str, str], ...]

    def to_json(self) -> str:
        return json_text(asdict(self))

    def to_markdown(self, uses: Mapping[str, str] | None = None) -> str:
        """One line per fact; ``uses``: what reads each hook (and ``parameters``), over ``USES``."""
        uses = {**USES, **(uses or {})}
        hooks = [f"{h}{d}" + (f" ({uses[h]})" if h != "reduction" else "") for h, d in self.hooks]
        sets = "failure set l <= 0 and target g <= 0" if self.has_target else "failure set l <= 0; no target g"
        return "\n".join([self.description, f"state: {', '.join(self.state_names)}",
                          f"sampling box: lo {self.box_lo}, hi {self.box_hi}",
                          f"parameters ({uses['parameters']}): {', '.join(self.parameters) or 'none'}",
                          f"presets: {', '.join(self.presets) or 'none'}",
                          f"objectives: {', '.join(self.objectives)} ({sets})", f"hooks: {'; '.join(hooks) or 'none'}"])


def system_card(name: str, preset_dirs: Sequence = ()) -> SystemCard:
    """The card of the system ``name`` (a spec), with the presets found in ``preset_dirs`` and the package."""
    import inspect

    import numpy as np

    from madr.objectives import OBJECTIVES, get_objective
    from madr.systems import make_system
    from madr.systems.registry import factory_parameters, resolve_factory
    from madr.training.config import available_presets

    factory = resolve_factory(name)
    sy = make_system(name)
    target = factory.__init__ if inspect.isclass(factory) else factory
    sig = inspect.signature(target).parameters
    if not inspect.isclass(factory) and getattr(factory, "system_parameters", None):  # e.g. a **kwargs wrapper
        sig = inspect.signature(type(sy).__init__).parameters
    params = []
    for p in factory_parameters(factory) or []:
        d = sig[p].default if p in sig else inspect.Parameter.empty
        params.append(f"{p}={d!r}" if d is not inspect.Parameter.empty else p)
    box = sy.sampling_box
    return SystemCard(name, sy.describe(), tuple(sy.state_names), np.round(box.lo, 4).tolist(),
                      np.round(box.hi, 4).tolist(), tuple(params), tuple(available_presets(name, preset_dirs or ())),
                      tuple(o for o in OBJECTIVES if sy.has_target or not get_objective(o).needs_target),
                      bool(sy.has_target), _hooks(sy))


def _hooks(sy) -> tuple[tuple[str, str], ...]:
    """(hook, detail) for each hook ``sy`` declares: reduction, evaluation_slice, brt_panels, initial_states,
    evaluation_subsets, task."""
    from madr.systems.base import System
    from madr.tasks import task_for

    hooks = []
    red = sy.reduction() if type(sy).reduction is not System.reduction else None
    if red is not None:
        hooks.append(("reduction", f" -> {red.system.name} ({red.note})"))
    if type(sy).evaluation_slice is not System.evaluation_slice:
        hooks.append(("evaluation_slice", ""))
    if type(sy).brt_panels is not System.brt_panels or sy.state_dim == 2:
        hooks.append(("brt_panels", ""))
    if sy.initial_state_protocols:
        hooks.append(("initial_states", f": {', '.join(sy.initial_state_protocols)}"))
    if type(sy).evaluation_subsets is not System.evaluation_subsets:
        hooks.append(("evaluation_subsets", ""))
    try:
        task_for(sy)
        hooks.append(("task", ""))
    except (ValueError, TypeError, AttributeError):  # no task, or the class's task does not fit these parameters
        pass
    return tuple(hooks)
