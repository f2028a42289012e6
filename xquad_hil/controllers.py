"""`--controller NAME`: every controller a flight can name. A shipped one (kk2, none,
pid, lqr, se3), a class in a file (`my.py:Mine`), in an importable module
(`package.module:Mine`), one written for RotorPy (`rotorpy:MODULE_OR_FILE:Class`, control/rotorpy.py),
or a policy trained in the gym envs (`policy:FILE.npz`, control/policy.py). Import failures are
one line naming the file and line, with the user's traceback below.
"""
from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from .config import ConfigError
from .control import params as P
from .control.slot import ControllerError, describe, source_of, user_frames

SHIPPED = {"pid": "xquad_hil.control.examples.pid:Pid",
           "lqr": "xquad_hil.control.examples.lqr:Lqr",
           "se3": "xquad_hil.control.examples.se3:Se3"}
KK2 = ("kk2", "none")            # the emulated KK-2; none: its sticks straight to the mixer
NAMES = (*KK2, *SHIPPED)


@dataclass(frozen=True)
class Loaded:
    """A controller class ready to be built: `new(airframe, rate_hz, params)`."""
    spec: str
    cls: type
    params: object                 # the Params instance to build with (defaults + file + --param)

    @property
    def name(self) -> str:
        return self.spec

    @property
    def observes(self) -> str:
        return getattr(self.cls, "observes", "sensors")

    def new(self, airframe, rate_hz: float):
        try:
            return self.cls(airframe, rate_hz, self.params)
        except ControllerError:
            raise
        except Exception as e:
            line, detail = describe(e, user_frames(e.__traceback__))
            raise ControllerError(f"controller {self.spec}: could not start: {line}", detail) from None

    def with_params(self, values: dict, source: str) -> "Loaded":
        return dataclasses.replace(self, params=P.build(type(self.params), values, source, self.params))


def _module_from_file(path: Path):
    name = f"xquad_user_{abs(hash(str(path.resolve())))}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(path.parent))          # its own helpers beside it import too
    try:
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    finally:
        sys.path.remove(str(path.parent))
    return mod


def import_object(ref: str, what: str = "controller"):
    """`FILE.py:Name` or `package.module:Name` -> the object; ControllerError on failure."""
    where, colon, attr = ref.rpartition(":")
    if not colon or not where or not attr:
        raise ConfigError(f"--controller {ref!r}: expected {', '.join(NAMES)}, FILE.py:Class, "
                          f"package.module:Class, rotorpy:MODULE_OR_FILE:Class or policy:FILE.npz")
    is_file = where.endswith(".py") or os.sep in where
    if is_file and not Path(where).is_file():
        raise ConfigError(f"--controller {ref!r}: {where}: file not found")
    try:
        mod = _module_from_file(Path(where)) if is_file else importlib.import_module(where)
    except ModuleNotFoundError as e:
        if not is_file and e.name and where.startswith(e.name):
            raise ConfigError(f"--controller {ref!r}: no module named {e.name!r}") from None
        line, detail = describe(e, user_frames(e.__traceback__))
        raise ControllerError(f"{what} {ref}: import failed: {line}", detail) from None
    except Exception as e:
        line, detail = describe(e, user_frames(e.__traceback__))
        raise ControllerError(f"{what} {ref}: import failed: {line}", detail) from None
    obj = getattr(mod, attr, None)
    if obj is None:
        raise ConfigError(f"--controller {ref!r}: {getattr(mod, '__file__', where)} has no {attr!r}")
    return obj


def _checked_class(cls, ref: str) -> type:
    if not isinstance(cls, type) or not callable(getattr(cls, "update", None)):
        raise ConfigError(f"--controller {ref!r}: {source_of(cls)}: not a controller class "
                          f"(needs __init__(airframe, rate_hz, params) and update(inputs))")
    try:
        P.specs(getattr(cls, "Params"))
    except AttributeError:
        raise ConfigError(f"--controller {ref!r}: {source_of(cls)}: no Params "
                          f"(a frozen dataclass; control.api.NoParams for none)") from None
    except TypeError as e:
        raise ConfigError(f"--controller {ref!r}: {source_of(cls)}: {e}") from None
    return cls


def load(spec: str, params_file: str | Path | None = None, assignments=(), preset: dict | None = None,
         preset_source: str = "") -> Loaded:
    """The controller named by `spec`, with its parameters: declared defaults, then `preset`
    (a scenario's switches), the TOML file, then each NAME=VALUE (strict: unknown name,
    wrong type, out of range)."""
    if spec in KK2:
        from .kk2.controller import Kk2Controller, Kk2Params, make_board
        board = make_board("kk2", feedback=spec == "kk2")
        cls, base = Kk2Controller, Kk2Params(**dataclasses.asdict(board.s))
    elif spec.startswith("policy:"):
        from .control.policy import policy_class
        cls = policy_class(spec[len("policy:"):], spec)
        base = cls.Params()
    elif spec.startswith("rotorpy:"):
        from .control.rotorpy import adapter_for
        cls = adapter_for(import_object(spec[len("rotorpy:"):], "RotorPy controller"), spec)
        base = cls.Params()
    else:
        cls = _checked_class(import_object(SHIPPED.get(spec, spec)), spec)
        base = cls.Params()
    loaded = Loaded(spec, cls, base)
    if preset:
        loaded = loaded.with_params({k: v for k, v in preset.items() if hasattr(base, k)}, preset_source)
    if params_file is not None:
        loaded = dataclasses.replace(loaded, params=P.load_file(cls.Params, params_file, loaded.params))
    values = dict(assignments)
    if values:
        loaded = loaded.with_params(values, "--param")
    return loaded
