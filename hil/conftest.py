"""HIL fixtures (the rig: ``_rig.py``; the timing rule: ``_hil.py``)."""

from _rig import full_plan, paper_task, rig, short_plan, short_task  # noqa: F401
