"""The planner: every model's slabs, resolutions, diffuse channel and codec chosen from the
animation itself, each with its reason (`formats/plan.md`)."""
from lftools._exports import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, dict.fromkeys(
    ["PlanOptions", "plan_scene", "planned_document", "write_plan", "read_plan", "slab_usage"], "planner"))
