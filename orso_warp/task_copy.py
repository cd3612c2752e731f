"""A run folder's own copy of a task given as a file, so the run does not depend on the working folder.

``orso-warp train --task my_task/reacher.py`` copies the task file, its MJCF (with every file the MJCF
names: includes, meshes, textures, height fields, skins) and its human reward into ``RUN_DIR/task/``,
keeping their layout relative to the task file's folder, and ``config.json`` keeps both the task file's
absolute path (``task``) and the copy (``task_copy``, relative to the run folder). ``record``, ``export``,
``play`` and ``--resume`` load the copy: they work from any working folder and after the original moved
or changed. A file outside the task file's folder (e.g. a shipped reward) is not copied; the copy then
reads it from its absolute path. Shipped tasks, given by name, are not copied (they are the package's).
"""

from __future__ import annotations

import logging
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

from orso_warp.task import Task, task_source

log = logging.getLogger(__name__)

TASK_DIR = "task"
ASSET_DIRS = {"mesh": "meshdir", "skin": "meshdir", "texture": "texturedir", "hfield": "texturedir"}
"""MJCF asset elements with files, and the compiler attribute that gives their folder (else assetdir)."""


def mjcf_files(path: Path) -> list[Path]:
    """The MJCF file and every file it names, recursively through ``<include>`` (MuJoCo resolves includes
    against the top file's folder and assets against meshdir/texturedir/assetdir)."""
    path = Path(path).resolve()
    root, files, todo = path.parent, [], [path]
    while todo:
        f = todo.pop()
        if f in files or not f.is_file():
            continue
        files.append(f)
        try:
            tree = ET.parse(f)
        except ET.ParseError:  # load_mjcf reports a malformed file; here it is just copied
            continue
        compiler = tree.find(".//compiler")
        dirs = {} if compiler is None else compiler.attrib
        for el in tree.iter():
            if el.tag == "include" and "file" in el.attrib:
                todo.append(root / el.attrib["file"])
            elif el.tag in ASSET_DIRS:
                folder = root / dirs.get(ASSET_DIRS[el.tag], dirs.get("assetdir", ""))
                files += [folder / v for k, v in el.attrib.items() if k.startswith("file") and (folder / v).is_file()]
    return files


def copy_task(run_path: Path, task: Task, task_arg: str) -> dict[str, str]:
    """Copy a file task into ``run_path/task/``; returns the config.json entries that name it
    (``{"task": absolute path, "task_copy": "task/<file>"}``), or {} for a task given by name."""
    if not task_arg.endswith(".py"):
        return {}
    # The file that defined the task object: task_arg, or a byte-identical file registered before it.
    source = task_source(task.name) or Path(task_arg).resolve()
    dest = Path(run_path) / TASK_DIR
    for f in dict.fromkeys([source, *mjcf_files(task.mjcf), task.human_reward.resolve()]):
        try:
            rel = f.relative_to(source.parent)
        except ValueError:
            log.warning("task %s: %s is outside the task's folder; not copied into the run folder", task.name, f)
            continue
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, dest / rel)
    return {"task": str(Path(task_arg).resolve()), "task_copy": f"{TASK_DIR}/{source.name}"}


def run_config(run_path: Path, saved: dict) -> dict:
    """A run folder's config.json as ``OrsoConfig.from_dict`` takes it: ``task`` is the run's own copy
    of its task file when it has one (made absolute), and the ``task_copy`` entry is dropped."""
    cfg = dict(saved)
    copy = cfg.pop("task_copy", None)
    if copy is not None:
        path = (Path(run_path) / copy).resolve()
        if not path.is_file():
            raise FileNotFoundError(f"the run's copy of its task is missing: {path} (from {cfg['task']})")
        cfg["task"] = str(path)
    return cfg
