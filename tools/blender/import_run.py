"""Open a pericloth run directory in Blender (3.4 or later).

From a shell (no window; ``--save`` writes a .blend to open later)::

    blender -b --factory-startup --python tools/blender/import_run.py -- RUN_DIR [--save out.blend]

or with a window (``blender --python tools/blender/import_run.py -- RUN_DIR``), or from Blender's
Text editor (set ``RUN_DIR`` below and press Run Script), or from Python inside Blender::

    import sys; sys.path.append("/path/to/pericloth/tools/blender")
    from import_run import import_run
    obj = import_run("/path/to/run")

What it makes:

- one mesh object (named after the scene) with the vertices and triangles of
  ``frame_00000.ply`` (or ``.obj``), read by this script in file order, so vertex ``i`` of the
  object is vertex ``i`` of every frame file and of the point cache (every membrane of the run
  is part of this one mesh; obstacles are not imported);
- a Mesh Cache modifier reading ``animation.pc2`` (``cache_format = 'PC2'``, time mode
  ``FRAME``, play mode ``SCENE``) with ``forward_axis = 'POS_Y'`` and ``up_axis = 'POS_Z'``,
  the pair for which Blender applies no axis conversion: the evaluated local vertex
  coordinates are the cache's f32 numbers unchanged;
- the object rotated 90 degrees about X, so pericloth's Y up (SI metres) becomes Blender's
  Z up: pericloth ``(x, y, z)`` is shown at Blender ``(x, -z, y)``. The vertex data itself is
  not changed;
- the scene's frame rate from ``scene.toml`` (``[output] frame_rate``) and its frame range
  from the point cache's header: Blender frame ``k`` shows pericloth frame ``k``
  (``frame_0000k.ply``), from ``frame_start`` = the cache's first frame (0 for a run) to
  ``frame_end`` = its last frame. With the modifier's ``frame_start`` set to the cache's
  start frame and ``frame_scale`` = 1 / (the cache's frames between samples, 1 for a run),
  Blender's sample index is ``k - start``, and Blender time ``k / fps`` is the simulated time.

From the command line, the startup file's default cube is removed (``--keep-cube`` keeps it);
its camera and light stay. Options after ``--``: ``--save FILE.blend`` saves the result (the
cache path is stored relative to the .blend, ``//…``); ``--check-frames 0,1,5 --check-out
result.json`` (used by ``tests/blender.rs``) sets each listed frame, evaluates the depsgraph
and writes the evaluated local vertex coordinates, the world matrix and the scene settings to
a JSON file.
"""

import json
import math
import os
import struct
import sys

import bpy

# Set this to a run directory to run the script from Blender's Text editor.
RUN_DIR = ""

PC2_SIGNATURE = b"POINTCACHE2\0"


# ---------------------------------------------------------------------------------------------
# Readers (no Blender importer: the vertex order must be the file's)
# ---------------------------------------------------------------------------------------------

_PLY_TYPES = {
    "char": "b", "int8": "b", "uchar": "B", "uint8": "B",
    "short": "h", "int16": "h", "ushort": "H", "uint16": "H",
    "int": "i", "int32": "i", "uint": "I", "uint32": "I",
    "float": "f", "float32": "f", "double": "d", "float64": "d",
}


def read_ply(path):
    """Vertices ``[(x, y, z)]`` and faces ``[(i, j, k, ...)]`` of a PLY file, in file order.

    Reads ``ascii 1.0``, ``binary_little_endian 1.0`` and ``binary_big_endian 1.0``; uses the
    ``vertex`` element's x, y, z and the ``face`` element's ``vertex_indices`` (or
    ``vertex_index``) list, and reads past every other property and element."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError(f"{path}: not a PLY file")
    body = data.index(b"\n", end) + 1
    fmt = None
    elements = []  # [name, count, [(name, type) or (name, ("list", count_type, item_type))]]
    for line in data[:end].decode("ascii", "replace").splitlines():
        words = line.split()
        if not words:
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            elements.append([words[1], int(words[2]), []])
        elif words[0] == "property":
            if words[1] == "list":
                elements[-1][2].append((words[4], ("list", words[2], words[3])))
            else:
                elements[-1][2].append((words[2], words[1]))
    verts, faces = [], []
    if fmt == "ascii":
        tokens = data[body:].split()
        pos = 0

        def take(_type):
            nonlocal pos
            pos += 1
            return float(tokens[pos - 1])
    elif fmt in ("binary_little_endian", "binary_big_endian"):
        order = "<" if fmt == "binary_little_endian" else ">"
        pos = body

        def take(type_name):
            nonlocal pos
            code = order + _PLY_TYPES[type_name]
            (value,) = struct.unpack_from(code, data, pos)
            pos += struct.calcsize(code)
            return value
    else:
        raise ValueError(f"{path}: unknown PLY format {fmt!r}")
    for name, count, props in elements:
        if fmt != "ascii" and name in ("vertex", "face"):
            fast = _binary_element(data, pos, order, count, props, name)
            if fast is not None:
                records, pos = fast
                (verts if name == "vertex" else faces).extend(records)
                continue
        for _ in range(count):
            values = {}
            for prop, kind in props:
                if isinstance(kind, tuple):
                    n = int(take(kind[1]))
                    values[prop] = [int(take(kind[2])) for _ in range(n)]
                else:
                    values[prop] = take(kind)
            if name == "vertex":
                verts.append((values["x"], values["y"], values["z"]))
            elif name == "face":
                face = values.get("vertex_indices", values.get("vertex_index"))
                if face is not None:
                    faces.append(tuple(face))
    return verts, faces


def _binary_element(data, pos, order, count, props, name):
    """Fast path for a binary ``vertex`` element of scalars or a ``face`` element of one list
    of triangles: ``(records, end)``, or None where the general reader must do it."""
    if name == "vertex" and all(not isinstance(k, tuple) for _, k in props):
        record = struct.Struct(order + "".join(_PLY_TYPES[k] for _, k in props))
        end = pos + record.size * count
        if end > len(data):
            return None
        names = [p for p, _ in props]
        try:
            ix, iy, iz = names.index("x"), names.index("y"), names.index("z")
        except ValueError:
            return None
        rows = record.iter_unpack(data[pos:end])
        return [(r[ix], r[iy], r[iz]) for r in rows], end
    if name == "face" and len(props) == 1 and isinstance(props[0][1], tuple):
        _, count_type, item_type = props[0][1]
        record = struct.Struct(order + _PLY_TYPES[count_type] + 3 * _PLY_TYPES[item_type])
        end = pos + record.size * count
        if end > len(data):
            return None
        rows = list(record.iter_unpack(data[pos:end]))
        if any(r[0] != 3 for r in rows):  # not all triangles: the general reader
            return None
        return [r[1:] for r in rows], end
    return None


def read_obj(path):
    """Vertices and faces of a Wavefront OBJ file (``v`` and ``f`` lines), in file order."""
    verts, faces = [], []
    with open(path, encoding="utf-8") as f:
        for line in f:
            words = line.split()
            if not words:
                continue
            if words[0] == "v":
                verts.append(tuple(float(w) for w in words[1:4]))
            elif words[0] == "f":
                idx = [int(w.split("/")[0]) for w in words[1:]]
                faces.append(tuple(i - 1 if i > 0 else len(verts) + i for i in idx))
    return verts, faces


def read_pc2_header(path):
    """The header of a ``.pc2`` point cache: points, start frame, sample rate (frames between
    two samples) and the number of samples."""
    with open(path, "rb") as f:
        head = f.read(32)
    if len(head) < 32 or head[:12] != PC2_SIGNATURE:
        raise ValueError(f"{path}: not a POINTCACHE2 file")
    _version, points, start, rate, samples = struct.unpack("<iiffi", head[12:32])
    return {"points": points, "start_frame": start, "sample_rate": rate, "samples": samples}


def read_scene_toml(path):
    """``(name, frame_rate)`` from a run's ``scene.toml`` (either may be None)."""
    try:
        import tomllib  # Python 3.11 (Debian's Blender)

        with open(path, "rb") as f:
            doc = tomllib.load(f)
        return doc.get("name"), doc.get("output", {}).get("frame_rate")
    except ImportError:
        pass
    # Python 3.10 (Blender's own builds up to 3.6): the two keys by hand.
    name, rate, table = None, None, ""
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.split("#", 1)[0].strip()
            if line.startswith("["):
                table = line.strip("[]").strip()
            elif "=" in line:
                key, value = (s.strip() for s in line.split("=", 1))
                if table == "" and key == "name":
                    name = value.strip("\"'")
                elif table == "output" and key == "frame_rate":
                    rate = float(value)
    return name, rate


# ---------------------------------------------------------------------------------------------
# The import
# ---------------------------------------------------------------------------------------------


def import_run(run_dir, scene=None, name=None):
    """Adds the membranes of the pericloth run in ``run_dir`` to ``scene`` (default: the
    context's) as one mesh object animated by a Mesh Cache modifier, sets the scene's frame
    range and frame rate (see the module's description) and returns the object."""
    run_dir = os.path.abspath(bpy.path.abspath(run_dir))
    scene = scene or bpy.context.scene
    ply = os.path.join(run_dir, "frame_00000.ply")
    obj_file = os.path.join(run_dir, "frame_00000.obj")
    if os.path.exists(ply):
        verts, faces = read_ply(ply)
    elif os.path.exists(obj_file):
        verts, faces = read_obj(obj_file)
    else:
        raise FileNotFoundError(f"{run_dir}: no frame_00000.ply or frame_00000.obj")

    scene_name, frame_rate = None, None
    toml_path = os.path.join(run_dir, "scene.toml")
    if os.path.exists(toml_path):
        scene_name, frame_rate = read_scene_toml(toml_path)
    name = name or scene_name or os.path.basename(run_dir.rstrip(os.sep)) or "pericloth"

    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.polygons.foreach_set("use_smooth", [True] * len(mesh.polygons))
    mesh.update()
    if len(mesh.vertices) != len(verts):
        raise RuntimeError(f"{name}: {len(mesh.vertices)} vertices made of {len(verts)}")
    obj = bpy.data.objects.new(name, mesh)
    scene.collection.objects.link(obj)
    # pericloth is Y up, Blender Z up: +90 degrees about X takes (x, y, z) to (x, -z, y).
    obj.rotation_mode = "XYZ"
    obj.rotation_euler = (math.pi / 2.0, 0.0, 0.0)
    obj["pericloth_run"] = run_dir

    pc2 = os.path.join(run_dir, "animation.pc2")
    head = read_pc2_header(pc2) if os.path.exists(pc2) else None
    if head is None or head["samples"] == 0:
        print(f"pericloth: {pc2} is missing or empty; the mesh is frame 0 and not animated")
        first, last = 0, 0
    else:
        if head["points"] != len(verts):
            raise ValueError(
                f"{pc2}: {head['points']} points, but frame 0 has {len(verts)} vertices"
            )
        rate = head["sample_rate"] or 1.0
        first = int(round(head["start_frame"]))
        last = int(round(head["start_frame"] + rate * (head["samples"] - 1)))
        mod = obj.modifiers.new("pericloth cache", "MESH_CACHE")
        mod.cache_format = "PC2"
        mod.filepath = pc2
        # Blender converts the cache from (forward_axis, up_axis) to its own (+Y, +Z): this
        # pair is the identity (no conversion); the object's rotation turns Y up into Z up.
        mod.forward_axis = "POS_Y"
        mod.up_axis = "POS_Z"
        mod.flip_axis = set()
        mod.deform_mode = "OVERWRITE"
        mod.factor = 1.0
        mod.interpolation = "LINEAR"  # exact at whole frames; blends subframes (motion blur)
        # In FRAME mode Blender reads sample (scene frame * frame_scale - frame_start) and
        # ignores the header's start frame: scene frame k reads sample (k - start) / rate,
        # which is pericloth frame k.
        mod.time_mode = "FRAME"
        mod.play_mode = "SCENE"
        mod.frame_scale = 1.0 / rate
        mod.frame_start = head["start_frame"] / rate

    scene.frame_start = first
    scene.frame_end = last
    scene.frame_current = first
    if frame_rate:
        fps = max(1, int(round(frame_rate)))
        scene.render.fps = fps
        scene.render.fps_base = fps / frame_rate
    return obj


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def check_frames(obj, frames, out_path):
    """Writes, for each scene frame in ``frames``, the evaluated local vertex coordinates of
    ``obj`` (after its modifiers, before its rotation) to the JSON file ``out_path``."""
    scene = bpy.context.scene
    result = {
        "blender_version": bpy.app.version_string,
        "object": obj.name,
        "scene_frame_start": scene.frame_start,
        "scene_frame_end": scene.frame_end,
        "fps": scene.render.fps,
        "fps_base": scene.render.fps_base,
        "frames": {},
    }
    for frame in frames:
        scene.frame_set(frame)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        coords = [0.0] * (3 * len(mesh.vertices))
        mesh.vertices.foreach_get("co", coords)
        evaluated.to_mesh_clear()
        result["frames"][str(frame)] = coords
        result["matrix_world"] = [list(row) for row in evaluated.matrix_world]
    result["modifiers"] = [
        {
            "type": m.type,
            "cache_format": m.cache_format,
            "forward_axis": m.forward_axis,
            "up_axis": m.up_axis,
            "frame_start": m.frame_start,
            "frame_scale": m.frame_scale,
        }
        for m in obj.modifiers
        if m.type == "MESH_CACHE"
    ]
    with open(out_path, "w", encoding="utf-8") as f:
        json.dump(result, f)


def main(argv):
    import argparse

    parser = argparse.ArgumentParser(
        prog="blender -b --factory-startup --python tools/blender/import_run.py --",
        description="Open a pericloth run directory in Blender.",
    )
    parser.add_argument("run_dir", help="a pericloth run directory (pericloth run ... --out DIR)")
    parser.add_argument("--save", metavar="FILE.blend", help="save the scene to this .blend")
    parser.add_argument("--check-frames", metavar="K,K,...", help="frames to evaluate (tests)")
    parser.add_argument("--check-out", metavar="FILE.json", help="where --check-frames writes")
    parser.add_argument(
        "--keep-cube", action="store_true", help="keep the startup file's default cube"
    )
    args = parser.parse_args(argv)
    if not bpy.data.filepath and not args.keep_cube:
        # Blender's startup scene: its 2 m cube at the origin would hide the cloth.
        cube = bpy.data.objects.get("Cube")
        if cube is not None and cube.type == "MESH" and len(cube.data.vertices) == 8:
            bpy.data.objects.remove(cube)
    obj = import_run(args.run_dir)
    if args.save:
        blend = os.path.abspath(args.save)
        bpy.ops.wm.save_as_mainfile(filepath=blend)
        # Now that "//" means the .blend's folder: the cache path relative to it, so that the
        # two can move together.
        for m in obj.modifiers:
            if m.type == "MESH_CACHE":
                try:
                    m.filepath = bpy.path.relpath(m.filepath)
                except ValueError:  # another drive (Windows): keep it absolute
                    pass
        paths = bpy.context.preferences.filepaths
        versions, paths.save_version = paths.save_version, 0  # no .blend1 of the first save
        try:
            bpy.ops.wm.save_mainfile()
        finally:
            paths.save_version = versions
    if args.check_frames:
        frames = [int(k) for k in args.check_frames.split(",") if k.strip()]
        check_frames(obj, frames, args.check_out or "blender_check.json")
    scene = bpy.context.scene
    fps = scene.render.fps / scene.render.fps_base
    print(
        f"pericloth: {obj.name}: {len(obj.data.vertices)} vertices, frames "
        f"{scene.frame_start}..{scene.frame_end} at {fps:g} fps"
        + (f", saved {args.save}" if args.save else "")
    )


if __name__ == "__main__":
    if "--" in sys.argv:
        try:
            main(sys.argv[sys.argv.index("--") + 1:])
        except SystemExit as e:  # argparse: --help or a usage error
            if bpy.app.background and e.code:
                raise
        except Exception:
            if bpy.app.background:  # exit code 1 instead of Blender's 0
                import traceback

                traceback.print_exc()
                sys.exit(1)
            raise
    elif RUN_DIR:
        import_run(RUN_DIR)
    else:
        print(__doc__)
        if bpy.app.background:
            sys.exit(2)
