"""robomimic HDF5 datasets, written and read with h5py in robomimic's layout:

``data`` (attrs ``total``: samples in all, ``env_args``: JSON) holds ``demo_0 … demo_N-1``, each
with attr ``num_samples`` and datasets ``obs/joint_pos`` and ``next_obs/joint_pos`` (T,5),
``states`` (T,5: the joint angles are the whole state), ``actions`` (T,5: the next sample's
angles, the last sample's own at the end), ``rewards`` (T: 1 at the grasp, the last sample) and
``dones`` (T: 1 at the last sample). ``mask/train`` and ``mask/valid`` name the demos of a split
(every tenth non-rejected demo is for validation; rejected demos are in neither), and
``mask/accepted`` / ``mask/rejected`` carry the labels as robomimic filter keys. What robomimic has no
place for (rate, task, notes, status, tags, segments, the demo's id) is a JSON attr ``teachbench`` on
each demo, so a round trip loses nothing.
"""

from __future__ import annotations

import io
import json

import h5py
import numpy as np

from server.core.records import (
    MAX_SAMPLES,
    DemoRecord,
    FormatError,
    ImportBudget,
    LabelledDemo,
    validate_arm,
    validate_rate,
    validate_samples,
)
from server.robot.kinematics import arm_joint_names

ENV_NAME = "teachbench/PepperGraspCube"
GYM_ENV_TYPE = 2  # robomimic's EnvType.GYM_TYPE: the closest to "not robosuite"
VALID_EVERY = 10
MAX_DEMOS = 10_000
MAX_OBJECTS = 100_000  # groups and datasets walked before anything is read
# Filters that only transform the file's own bytes: deflate, shuffle, fletcher32, lzf. Any other
# would be a plugin HDF5 loads from the server's disk.
SAFE_FILTERS = {h5py.h5z.FILTER_DEFLATE, h5py.h5z.FILTER_SHUFFLE, h5py.h5z.FILTER_FLETCHER32, h5py.h5z.FILTER_LZF}
while h5py.h5pl.size():  # and no directory to load filter plugins from, whatever HDF5_PLUGIN_PATH says
    h5py.h5pl.remove(0)


def validation_split(demos: list[LabelledDemo]) -> tuple[list[int], list[int]]:
    """Indices of the train and valid demos: rejected demos in neither, every tenth of the rest valid."""
    usable = [i for i, (_, labels) in enumerate(demos) if labels.get("status") != "rejected"]
    valid = usable[VALID_EVERY - 1 :: VALID_EVERY]
    return [i for i in usable if i not in valid], valid


def write_robomimic(demos: list[LabelledDemo]) -> bytes:
    """One robomimic HDF5 file of ``demos`` (one arm: the joint list is the env's); ValueError when
    they mix arms or there are none."""
    if not demos:
        raise ValueError("nothing to export: no demos match")
    arms = sorted({d.arm for d, _ in demos})
    if len(arms) > 1:
        raise ValueError("a robomimic dataset has one robot: export the left and right arms separately")
    buffer = io.BytesIO()
    with h5py.File(buffer, "w") as file:
        data = file.create_group("data")
        data.attrs["total"] = sum(len(d.samples) for d, _ in demos)
        env_kwargs = {"robot": "pepper", "arm": arms[0], "joint_names": arm_joint_names(arms[0])}
        data.attrs["env_args"] = json.dumps({"env_name": ENV_NAME, "type": GYM_ENV_TYPE, "env_kwargs": env_kwargs})
        for i, (demo, labels) in enumerate(demos):
            group = data.create_group(f"demo_{i}")
            samples = np.asarray(demo.samples, np.float64)
            count = len(samples)
            group.attrs["num_samples"] = count
            ours = {"rate_hz": demo.rate_hz, "task": demo.task, "notes": demo.notes, "meta": demo.meta, **labels}
            group.attrs["teachbench"] = json.dumps(ours)
            following = np.vstack([samples[1:], samples[-1:]])
            group.create_dataset("obs/joint_pos", data=samples, compression="gzip")
            group.create_dataset("next_obs/joint_pos", data=following, compression="gzip")
            group.create_dataset("states", data=samples, compression="gzip")
            group.create_dataset("actions", data=following, compression="gzip")
            ends = np.zeros(count)
            ends[-1] = 1.0
            group.create_dataset("rewards", data=ends)
            group.create_dataset("dones", data=ends.astype(np.int64))
        train, valid = validation_split(demos)
        masks = {
            "train": train,
            "valid": valid,
            "accepted": [i for i, (_, labels) in enumerate(demos) if labels.get("status") == "accepted"],
            "rejected": [i for i, (_, labels) in enumerate(demos) if labels.get("status") == "rejected"],
        }
        for key, members in masks.items():
            file.create_dataset(f"mask/{key}", data=np.array([f"demo_{i}" for i in members], dtype="S"))
    return buffer.getvalue()


def _demo_number(name: str) -> int:
    return int(name.removeprefix("demo_")) if name.removeprefix("demo_").isdigit() else -1


def refuse_outside_reaches(file: h5py.File, where: str) -> None:
    """FormatError, before any value is read, when the file could make HDF5 read anything but its
    own bytes: an external or soft link, external raw storage, a virtual dataset, a filter plugin."""
    seen: set = set()
    pending: list[tuple[str, h5py.Group]] = [("/", file)]
    while pending:
        path, group = pending.pop()
        for name in group:
            here = f"{where}: {path.rstrip('/')}/{name}"
            link = group.get(name, getlink=True)
            if not isinstance(link, h5py.HardLink):
                kind = "an external link" if isinstance(link, h5py.ExternalLink) else "a soft link"
                raise FormatError(f"{here} is {kind}: links that point elsewhere are refused")
            item = group[name]
            if item.id in seen:
                continue
            seen.add(item.id)
            if len(seen) > MAX_OBJECTS:
                raise FormatError(f"{where}: more than {MAX_OBJECTS} groups and datasets")
            if isinstance(item, h5py.Group):
                pending.append((f"{path.rstrip('/')}/{name}", item))
            elif isinstance(item, h5py.Dataset):
                if item.external:
                    raise FormatError(f"{here} keeps its data in external files: refused")
                if item.is_virtual:
                    raise FormatError(f"{here} is a virtual dataset (data from other files): refused")
                plist = item.id.get_create_plist()
                for k in range(plist.get_nfilters()):
                    code = plist.get_filter(k)[0]
                    if code not in SAFE_FILTERS:
                        raise FormatError(f"{here} uses HDF5 filter {code}: only deflate, shuffle, lzf, fletcher32")


def read_robomimic(data: bytes, where: str, budget: ImportBudget | None = None) -> list[LabelledDemo]:
    """The demos of a robomimic HDF5 file (ours, or anyone's whose ``obs/joint_pos`` is a Pepper arm's
    five joints with ``env_args`` naming the arm and a rate); FormatError naming what does not fit.
    The whole file is checked for what reaches outside it, and each dataset's shape is charged to
    ``budget``, before a value is read."""
    budget = ImportBudget() if budget is None else budget
    try:
        file = h5py.File(io.BytesIO(data), "r")
    except OSError:
        raise FormatError(f"{where}: not an HDF5 file") from None
    with file:
        refuse_outside_reaches(file, where)
        if not isinstance(file.get("data"), h5py.Group):
            raise FormatError(f"{where}: no 'data' group: not a robomimic dataset")
        group = file["data"]
        try:
            env = json.loads(group.attrs.get("env_args", "{}"))
            env_kwargs = env.get("env_kwargs", {}) if isinstance(env, dict) else {}
        except (TypeError, ValueError, RecursionError):
            raise FormatError(f"{where}: data.attrs['env_args'] is not JSON") from None
        names = sorted((n for n in group if n.startswith("demo_")), key=_demo_number)
        if not names:
            raise FormatError(f"{where}: the dataset has no demo_N groups")
        if len(names) > MAX_DEMOS:
            raise FormatError(f"{where}: {len(names)} demos is more than the {MAX_DEMOS} accepted in one file")
        total = 0
        for name in names:
            positions = group[name].get("obs/joint_pos")
            if not isinstance(positions, h5py.Dataset) or positions.ndim != 2 or positions.shape[1] != 5:
                shape = getattr(positions, "shape", None)
                raise FormatError(f"{where}: {name}/obs/joint_pos must be (T, 5) joint angles, got {shape}")
            if positions.dtype.kind not in "fiu":
                raise FormatError(f"{where}: {name}/obs/joint_pos holds {positions.dtype}, not numbers")
            if positions.shape[0] > MAX_SAMPLES:
                raise FormatError(f"{where}: {name} has {positions.shape[0]} samples, more than {MAX_SAMPLES}")
            if positions.dtype.itemsize > 8:
                raise FormatError(f"{where}: {name}/obs/joint_pos holds {positions.dtype}, wider than float64")
            total += positions.shape[0]
        if total > budget.samples_left:
            raise FormatError(f"{where}: {total:,} samples is more than one import may hold; import it in parts")
        budget.take_bytes(total * 5 * 8, where)  # read as float64, whatever the file's own type
        out = []
        for name in names:
            demo = group[name]
            here = f"{where}: {name}"
            try:
                ours = json.loads(demo.attrs.get("teachbench", "{}"))
            except (TypeError, ValueError, RecursionError):
                raise FormatError(f"{here}: attrs['teachbench'] is not JSON") from None
            if not isinstance(ours, dict):
                raise FormatError(f"{here}: attrs['teachbench'] must be an object")
            arm = validate_arm(ours.pop("arm", None) or env_kwargs.get("arm"), here)
            if env_kwargs.get("joint_names", arm_joint_names(arm)) != arm_joint_names(arm):
                raise FormatError(f"{where}: env_kwargs.joint_names is not the {arm} arm's {arm_joint_names(arm)}")
            rate = validate_rate(ours.pop("rate_hz", None) or env_kwargs.get("rate_hz"), here)
            samples = validate_samples(arm, demo["obs/joint_pos"][()], here, rate, show_values=False)
            meta = ours.pop("meta", {})
            demo_file = DemoRecord(
                arm,
                rate,
                samples,
                str(ours.pop("task", "grasp-cube")),
                "upload",
                str(ours.pop("notes", "")),
                meta if isinstance(meta, dict) else {},
            )
            out.append((demo_file, ours))
        return out
