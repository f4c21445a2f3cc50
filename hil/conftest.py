"""HIL fixtures (the helpers and their documentation live in ``_hil.py``)."""

from _hil import full_plan, paper_task, rig, short_plan, short_task  # noqa: F401
