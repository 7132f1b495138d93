"""What the settings models of the task kinds give the API and the CLI, generated, never hand-written.

* `overrides_model(model)`: the same fields, all optional and without defaults, with the same
  ranges and descriptions. POST /tasks validates its `params` with it (a bad value is a 422 that
  names the field), and OpenAPI shows every field with its range; the full model then validates
  the preset and the overrides together (`resolve`).
* `model_options(*models)` / `model_command(...)`: one Typer option per field (`lr_q` is
  `--lr-q`, a bool `--mirror/--no-mirror`, a Literal a choice, a structured field such as a nested
  model or a tuple JSON: `--target-color '{"hue_min": 200, "hue_max": 260}'`), each defaulting to
  "not given", so that a preset's values apply unless the command line names the field.
"""

from __future__ import annotations

import enum
import inspect
import json
import types
import typing
from copy import copy
from pathlib import Path
from typing import Any, Callable, Iterable, Literal, Mapping, Optional, Sequence

import typer
from pydantic import BaseModel, ConfigDict, ValidationError, create_model


class SettingsError(ValueError):
    """Settings that do not validate; `errors` are pydantic's, each with the field's path."""

    def __init__(self, errors: list[dict[str, Any]]):
        self.errors = [{"loc": [str(part) for part in e.get("loc", ())], "msg": str(e.get("msg", "")),
                        "type": str(e.get("type", ""))} for e in errors]
        super().__init__("; ".join(f"{'.'.join(e['loc']) or 'settings'}: {e['msg']}" for e in self.errors))


def resolve(model: type[BaseModel], *layers: Mapping[str, Any]) -> BaseModel:
    """`model` validated from the layers merged in order (later layers win); SettingsError if not."""
    merged: dict[str, Any] = {}
    for layer in layers:
        merged.update({key: value for key, value in layer.items() if value is not None})
    try:
        return model.model_validate(merged)
    except ValidationError as exc:
        raise SettingsError(exc.errors()) from None


def overrides_model(model: type[BaseModel], name: str | None = None) -> type[BaseModel]:
    """`model` with every field optional and defaulting to None (= not given), ranges kept."""
    fields = {}
    for field_name, info in model.model_fields.items():
        override = copy(info)
        override.default, override.default_factory = None, None
        fields[field_name] = (Optional[info.annotation], override)
    config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)
    return create_model(name or f"{model.__name__}Overrides", __config__=config, __doc__=model.__doc__, **fields)


# --- the command line --------------------------------------------------------------------------


def _scalar(annotation: Any) -> Any:
    """The field's type with Optional stripped, or None if it is not a command-line scalar."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _scalar(members[0]) if len(members) == 1 else None
    if origin is Literal or annotation in (bool, int, float, str, Path):
        return annotation
    return None


def _help(info) -> str:
    text = info.description or ""
    if info.is_required():
        text += " (required)"
    elif info.default is not None and not callable(info.default):
        text += f" (default {info.default})"
    return text.strip()


def model_options(*models: type[BaseModel], exclude: Iterable[str] = ()) -> list[inspect.Parameter]:
    """One keyword parameter per scalar field of `models`, as Typer options defaulting to None."""
    excluded, seen, parameters = set(exclude), set(), []
    for model in models:
        for name, info in model.model_fields.items():
            if name in excluded:
                continue
            if name in seen:
                raise ValueError(f"field {name!r} is defined by two of the models {[m.__name__ for m in models]}")
            seen.add(name)
            kind = _scalar(info.annotation)
            flag = "--" + name.replace("_", "-")
            if kind is None:  # a structured field (a nested model, a tuple): JSON, as in POST /tasks params
                option = typer.Option(None, flag, metavar="JSON", help=f"{_help(info)} (JSON, as in POST /tasks)")
                annotation: Any = Optional[str]
            elif kind is bool:
                option = typer.Option(None, f"{flag}/--no-{flag[2:]}", help=_help(info))
                annotation = Optional[bool]
            elif typing.get_origin(kind) is Literal:  # Typer offers an Enum's values as the choices
                choices = enum.Enum(f"{name}_choices", {str(v): str(v) for v in typing.get_args(kind)}, type=str)
                option = typer.Option(None, flag, help=_help(info))
                annotation = Optional[choices]
            else:
                option = typer.Option(None, flag, help=_help(info))
                annotation = Optional[kind]
            parameters.append(inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=option,
                                                annotation=annotation))
    return parameters


def model_command(group: typer.Typer, name: str, models: Sequence[type[BaseModel]],
                  run: Callable[[dict[str, Any]], None], help: str,
                  extra: Sequence[inspect.Parameter] = (), exclude: Iterable[str] = ()) -> None:
    """Register `name` on `group`: its options are the fields of `models` plus `extra`; `run` gets
    the options that were given (a dict without the Nones). A SettingsError becomes a usage error."""
    parameters = [*extra, *model_options(*models, exclude=[*exclude, *(p.name for p in extra)])]
    structured = {name for model in models for name, info in model.model_fields.items()
                  if _scalar(info.annotation) is None} - {p.name for p in extra}

    def command(**given: Any) -> None:
        values = {key: value.value if isinstance(value, enum.Enum) else value for key, value in given.items()}
        for key in structured & {k for k, v in values.items() if v is not None}:
            try:
                values[key] = json.loads(values[key])
            except ValueError as exc:
                raise typer.BadParameter(f"--{key.replace('_', '-')} is not JSON: {exc}") from None
        try:
            run({key: value for key, value in values.items() if value is not None})
        except SettingsError as exc:
            raise typer.BadParameter(str(exc)) from None

    command.__signature__ = inspect.Signature(parameters)  # type: ignore[attr-defined]
    command.__doc__ = help
    command.__name__ = name.replace("-", "_")
    group.command(name, help=help)(command)
