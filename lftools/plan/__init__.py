"""The planner: every model's slabs, resolutions, diffuse channel and codec chosen from the
animation itself, each with its reason (`formats/plan.md`).

`planner` proposes by rule (`plan_scene`) and keeps the budgets (`check_budget`, `BudgetError`);
`loop` measures and refines (`refine_plan`: bake, render against the ground truth, re-bake the
models that miss or overshoot); `measure` is what the loop and the corpus stage measure with.
"""
from lftools._exports import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    **dict.fromkeys(["PlanOptions", "plan_scene", "planned_document", "write_plan", "read_plan", "slab_usage",
                     "BudgetError", "check_budget", "shape_of", "mesh_shape"], "planner"),
    **dict.fromkeys(["refine_plan", "sample_frames"], "loop"),
    **dict.fromkeys(["Measurer", "Measurement"], "measure"),
})
