"""docs/protocol.md's per-kind section is what services/tasks/docs.py renders from the kinds."""

from __future__ import annotations

import pytest

from services.tasks import all_kinds
from services.tasks.docs import BEGIN, END, PROTOCOL_PAGE, page_with, render


def test_the_protocol_page_shows_the_contracts_and_settings_as_defined():
    page = PROTOCOL_PAGE.read_text()
    assert page_with(page, render()) == page, "docs/protocol.md is stale: run python -m services.tasks.docs"
    generated = page.split(BEGIN, 1)[1].split(END, 1)[0]
    for kind in all_kinds():
        assert f"### `{kind.name}`" in generated
        for stream in kind.contract.streams:
            assert f"| `{stream.name}` |" in generated
        for field in kind.settings.model_fields:
            assert f"| `{field}` |" in generated
    assert "| `lr_final` | float | `1.0` | [0, 1] |" in generated  # a range and a default, as the model says
    for kind in all_kinds():  # what each kind's preprocessing makes of the streams, where an owner reads it
        assert kind.contract.sees and f"What the learner sees: {kind.contract.sees}" in generated
    docking = generated.split("### `docking`", 1)[1].split("### `", 1)[0]
    assert "32 x 10" in docking and "`target_color`" in docking
    assert "| `target_color.hue_min` | float | `348.0` | [0, 360] |" in docking  # a nested model's fields
    with pytest.raises(ValueError, match="markers"):
        page_with("no markers here", "x")
