"""Plan-file helpers shared by the plan tests."""

from __future__ import annotations

import pytest

from bayes_tactile.workflows.plan.config import PlanConfigError, load_plan_config


def write_plan(tmp_path, text: str):
    """``text`` as the plan file ``p.toml`` in ``tmp_path``."""
    path = tmp_path / "p.toml"
    path.write_text(text)
    return path


def assert_refused(tmp_path, good: str, old: str, new: str, fragments) -> None:
    """``good`` with ``old`` replaced by ``new`` is refused in one line naming the file
    and holding every fragment (the key, the value as written, what is allowed)."""
    assert old in good
    path = write_plan(tmp_path, good.replace(old, new, 1))
    with pytest.raises(PlanConfigError) as err:
        load_plan_config(path)
    message = str(err.value)
    assert message.startswith(str(path)) and "\n" not in message
    for fragment in fragments:
        assert fragment in message, message
