"""Procedural benchmark tasks in the paper's four categories, rendered to RGB-D.

`generate_tasks(out_dir, n=100, seed=0)` writes n task directories (shared task format, see
pipeline/task.py) plus `index.json`. Each task is built from its own RNG stream
(`default_rng([seed, index])`), so the set is deterministic for a seed and tasks can be built in
parallel. Categories (n/4 each by default, in blocks):

* direct_surface          "put the battery on the table" / on top of a box / on top of a shelf
* relative_positioning    "to the left of the red mug", "between the mug and the bottle"
* semantic_disambiguation "the left blue tray", "the larger red bin", "the middle tray"
* variable_texture        "on the striped mat" among checkered / polka-dot / wooden / marble ...
* orientation (issue #23, after the first 100 when n > 100) "in the narrow tray", "in the slot
                          between the rails": a long object that fits only turned (orientation.py)

For every task the generator checks that P_GT (the held object's base point where it should rest)
is usable by a geometric pipeline: the object's footprint there is collision-free with clearance,
the scene camera sees the surface at P_GT and around it (no occluder), nothing is above the
footprint (a vertical top-down descent is possible), and the GT pixel lies inside the image.
Otherwise it re-samples the camera, then the layout.

Modules: config (categories, held objects, GenConfig), layout (the table and what stands on it),
categories (one builder per category), goals (P_GT and its region), wording (the instruction),
views (scene camera, usability checks, noisy frames, the held object's view), tasks (build + write).
"""
from .categories import BUILDERS
from .config import CATEGORIES, GENERATOR_VERSION, HELD_OBJECTS, GenConfig
from .goals import Goal, Resolver
from .layout import COLOURS, LIME, TARGET_COLOURS, Item, Layout
from .tasks import generate_task, generate_tasks
from .views import check_goal, footprint_probe, held_object_view, noisy_frame, sample_camera
from .wording import instruction_text

__all__ = ["BUILDERS", "CATEGORIES", "COLOURS", "GENERATOR_VERSION", "HELD_OBJECTS", "LIME", "TARGET_COLOURS", "GenConfig",
           "Goal", "Item", "Layout", "Resolver", "check_goal", "footprint_probe", "generate_task", "generate_tasks",
           "held_object_view", "instruction_text", "noisy_frame", "sample_camera"]
