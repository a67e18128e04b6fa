"""Blender side of the second renderer: builds a scene description in Cycles and renders it.

Runs inside an interpreter that has Blender's ``bpy`` module (``python blender_worker.py
SCENE.json``) or inside Blender itself (``blender -b --python blender_worker.py -- SCENE.json``).
It imports nothing from nser: ``bpy`` 5.0 pins numpy < 2 while the project runs on numpy 2, so
the two usually live in separate environments, and this file is the only code that crosses.

For each camera it writes ``<name>.png`` (the Cycles image, 8-bit sRGB) and ``<name>.npz`` with
``depth`` (optical-axis depth, m, float32; huge where no surface) and ``index`` (the object pass
index per pixel, uint16; 0 where the object has none). Frames already written are skipped, so an
interrupted render resumes. One line ``frame NAME SECONDS`` is printed per rendered frame.
"""

from __future__ import annotations

import json
import os
import sys
import time

import bpy
import numpy as np


def _srgb_to_linear(c: float) -> float:
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def _principled(name: str, rgba, roughness: float, metallic: float = 0.0, coat: float = 0.0):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*[_srgb_to_linear(c) for c in rgba[:3]], 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["Metallic"].default_value = metallic
    bsdf.inputs["Coat Weight"].default_value = coat
    return mat, bsdf


def _image_material(
    name: str, path: str, repeat: tuple[float, float], roughness: float, bump: float
):
    """A diffuse-ish material of an image texture repeated ``repeat`` times over the UV square."""
    mat, bsdf = _principled(name, (1, 1, 1, 1), roughness)
    nt = mat.node_tree
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = bpy.data.images.load(path)
    tex.extension = "REPEAT"
    tex.interpolation = "Linear"
    coord = nt.nodes.new("ShaderNodeTexCoord")
    mapping = nt.nodes.new("ShaderNodeMapping")
    mapping.inputs["Scale"].default_value = (repeat[0], repeat[1], 1.0)
    nt.links.new(coord.outputs["UV"], mapping.inputs["Vector"])
    nt.links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    if bump > 0:
        _bump(nt, bsdf, tex.outputs["Color"], bump)
    return mat


def _bump(nt, bsdf, height_socket, strength: float) -> None:
    b = nt.nodes.new("ShaderNodeBump")
    b.inputs["Strength"].default_value = strength
    nt.links.new(height_socket, b.inputs["Height"])
    nt.links.new(b.outputs["Normal"], bsdf.inputs["Normal"])


def _procedural_carpet(name: str, spec: dict):
    """A woven rug made by Blender's own texture nodes (bands of a wave texture, a Voronoi
    fleck and fibre noise with bump): no pixel of it comes from the twin's texture generator."""
    cols = spec["colors"]
    mat, bsdf = _principled(name, (1, 1, 1, 1), float(spec.get("roughness", 0.95)))
    nt = mat.node_tree
    coord = nt.nodes.new("ShaderNodeTexCoord")
    mapping = nt.nodes.new("ShaderNodeMapping")
    size = spec["size_m"]
    mapping.inputs["Scale"].default_value = (size[0], size[1], 1.0)  # object UV → metres
    nt.links.new(coord.outputs["UV"], mapping.inputs["Vector"])
    wave = nt.nodes.new("ShaderNodeTexWave")
    wave.wave_type = "RINGS"
    wave.inputs["Scale"].default_value = float(spec.get("ring_scale", 2.5))
    wave.inputs["Distortion"].default_value = 6.0
    wave.inputs["Detail"].default_value = 3.0
    wave.inputs["Detail Scale"].default_value = 1.5
    nt.links.new(mapping.outputs["Vector"], wave.inputs["Vector"])
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.interpolation = "CONSTANT"
    els = ramp.color_ramp.elements
    els[0].color = (*[_srgb_to_linear(c) for c in cols[0]], 1)
    els[1].position = 0.5
    els[1].color = (*[_srgb_to_linear(c) for c in cols[1 % len(cols)]], 1)
    e = els.new(0.85)
    e.color = (*[_srgb_to_linear(c) for c in cols[2 % len(cols)]], 1)
    nt.links.new(wave.outputs["Fac"], ramp.inputs["Fac"])
    fibre = nt.nodes.new("ShaderNodeTexNoise")  # tufts of ≈ 1 cm, then finer pile
    fibre.inputs["Scale"].default_value = float(spec.get("fibre_scale", 90.0))
    fibre.inputs["Detail"].default_value = 6.0
    fibre.inputs["Roughness"].default_value = 0.7
    nt.links.new(mapping.outputs["Vector"], fibre.inputs["Vector"])
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.blend_type = "MULTIPLY"
    mix.inputs["Factor"].default_value = 0.6
    nt.links.new(ramp.outputs["Color"], mix.inputs["A"])
    nt.links.new(fibre.outputs["Color"], mix.inputs["B"])
    nt.links.new(mix.outputs["Result"], bsdf.inputs["Base Color"])
    _bump(nt, bsdf, fibre.outputs["Fac"], float(spec.get("bump", 0.4)))
    return mat


def _plane(name: str, corners) -> bpy.types.Object:
    """A quad with corners (4, 3) in order (u0v0, u1v0, u1v1, u0v1) and UVs over [0, 1]²."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(c) for c in corners], [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UV")
    for loop, co in zip(mesh.loops, ((0, 0), (1, 0), (1, 1), (0, 1)), strict=True):
        uv.data[loop.index].uv = co
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _surface(s: dict) -> None:
    obj = _plane(s["name"], s["corners"])
    m = s["material"]
    if m["kind"] == "image":
        mat = _image_material(
            s["name"],
            m["image"],
            tuple(m.get("repeat", (1, 1))),
            float(m.get("roughness", 0.8)),
            float(m.get("bump", 0.0)),
        )
    elif m["kind"] == "procedural_carpet":
        mat = _procedural_carpet(s["name"], m)
    else:
        mat, _ = _principled(
            s["name"], m.get("color", (0.7, 0.7, 0.7, 1)), float(m.get("roughness", 0.8))
        )
    obj.data.materials.append(mat)
    obj.pass_index = int(s.get("pass_index", 0))


def _import(path: str) -> list:
    before = set(bpy.data.objects)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".obj":
        bpy.ops.wm.obj_import(filepath=path, forward_axis="Y", up_axis="Z")
    elif ext == ".stl":
        bpy.ops.wm.stl_import(filepath=path, forward_axis="Y", up_axis="Z")
    elif ext in (".glb", ".gltf"):
        bpy.ops.import_scene.gltf(filepath=path)
    elif ext == ".ply":
        bpy.ops.wm.ply_import(filepath=path, forward_axis="Y", up_axis="Z")
    else:
        raise SystemExit(f"blender_worker: cannot import mesh {path!r} (obj, stl, ply, glb, gltf).")
    return [o for o in bpy.data.objects if o not in before and o.type == "MESH"]


def _object(o: dict) -> None:
    """One visual shape: a mesh file or a primitive, placed by a 4×4 world matrix and a scale."""
    from mathutils import Matrix

    kind = o["kind"]
    if kind == "mesh":
        objs = _import(o["file"])
    else:
        if kind == "box":
            bpy.ops.mesh.primitive_cube_add(size=1.0)
        elif kind == "cylinder":
            bpy.ops.mesh.primitive_cylinder_add(radius=1.0, depth=1.0, vertices=48)
        elif kind == "sphere":
            bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, segments=48, ring_count=24)
        else:
            raise SystemExit(f"blender_worker: unknown object kind {kind!r}.")
        objs = [bpy.context.object]
    world = Matrix(o["matrix"]) @ Matrix.Diagonal((*o["scale"], 1.0))
    rgba = o.get("rgba", (0.8, 0.8, 0.8, 1.0))
    for ob in objs:
        ob.matrix_world = world @ ob.matrix_world
        ob.pass_index = int(o["pass_index"])
        keep = kind == "mesh" and any(
            m is not None and m.use_nodes and any(n.type == "TEX_IMAGE" for n in m.node_tree.nodes)
            for m in ob.data.materials
        )
        if not keep:  # untextured: a physically based plastic of the object's colour
            mat, _ = _principled(
                ob.name, rgba, float(o.get("roughness", 0.35)), 0.0, float(o.get("coat", 0.4))
            )
            ob.data.materials.clear()
            ob.data.materials.append(mat)
        for poly in ob.data.polygons:
            poly.use_smooth = bool(o.get("smooth", False))


def _light(lt: dict) -> None:
    data = bpy.data.lights.new(lt.get("name", "light"), lt.get("type", "AREA"))
    data.energy = float(lt["power_w"])
    data.color = tuple(lt.get("color", (1.0, 1.0, 1.0)))
    if data.type == "AREA":
        data.shape = "DISK"
        data.size = float(lt.get("size_m", 0.8))
    elif hasattr(data, "shadow_soft_size"):
        data.shadow_soft_size = float(lt.get("size_m", 0.1))
    obj = bpy.data.objects.new(data.name, data)
    obj.location = tuple(lt["position"])  # area lights face -z: straight down from the ceiling
    bpy.context.scene.collection.objects.link(obj)


def _setup(spec: dict) -> tuple:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    r = spec["render"]
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = int(r["samples"])
    scene.cycles.use_adaptive_sampling = True
    scene.cycles.adaptive_threshold = float(r.get("adaptive_threshold", 0.05))
    scene.cycles.caustics_reflective = scene.cycles.caustics_refractive = False
    scene.cycles.sample_clamp_indirect = 5.0
    scene.render.use_persistent_data = True  # keep the BVH and textures between frames
    scene.cycles.use_denoising = bool(r["denoise"])
    scene.cycles.max_bounces = int(r.get("max_bounces", 4))
    scene.cycles.seed = int(r.get("seed", 0))
    scene.render.threads_mode = "FIXED" if int(r.get("threads", 0)) > 0 else "AUTO"
    if int(r.get("threads", 0)) > 0:
        scene.render.threads = int(r["threads"])
    scene.render.resolution_x, scene.render.resolution_y = int(r["width"]), int(r["height"])
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.view_settings.view_transform = str(r.get("view_transform", "Standard"))
    scene.view_settings.exposure = float(r.get("exposure", 0.0))
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_depth = "8"
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (*spec["world"]["color"], 1.0)
    bg.inputs["Strength"].default_value = float(spec["world"]["strength"])
    scene.world = world
    for s in spec["surfaces"]:
        _surface(s)
    for o in spec["objects"]:
        _object(o)
    for lt in spec["lights"]:
        _light(lt)
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.data.sensor_fit = "HORIZONTAL"
    cam.data.clip_start, cam.data.clip_end = float(r["near"]), float(r["far"])
    vl = scene.view_layers[0]
    vl.use_pass_z = True
    vl.use_pass_object_index = True
    tree = bpy.data.node_groups.new("passes", "CompositorNodeTree")
    scene.compositing_node_group = tree
    layers = tree.nodes.new("CompositorNodeRLayers")
    out = tree.nodes.new("CompositorNodeOutputFile")
    out.format.media_type = "IMAGE"
    out.format.file_format = "OPEN_EXR"
    out.format.color_depth = "32"
    out.format.exr_codec = "ZIP"
    for name in ("Depth", "Object Index"):
        out.file_output_items.new("FLOAT", name)
        tree.links.new(layers.outputs[name], out.inputs[name])
    return scene, cam, out


def _read_exr(path: str, h: int, w: int) -> np.ndarray:
    img = bpy.data.images.load(path)
    buf = np.empty(h * w * 4, np.float32)
    img.pixels.foreach_get(buf)
    bpy.data.images.remove(img)
    return buf.reshape(h, w, 4)[::-1, :, 0]  # Blender's rows run bottom-up


def render_all(spec: dict) -> None:
    from mathutils import Matrix

    scene, cam, out = _setup(spec)
    r = spec["render"]
    w, h = int(r["width"]), int(r["height"])
    folder = spec["output_dir"]
    os.makedirs(folder, exist_ok=True)
    for c in spec["cameras"]:
        name = c["name"]
        png, npz = os.path.join(folder, name + ".png"), os.path.join(folder, name + ".npz")
        if os.path.isfile(png) and os.path.isfile(npz):
            continue
        t0 = time.perf_counter()
        cam.matrix_world = Matrix(c["matrix"])
        cam.data.angle = float(c["hfov_rad"])
        cam.data.shift_x, cam.data.shift_y = float(c["shift"][0]), float(c["shift"][1])
        tmp = os.path.join(folder, f".{name}_")
        out.directory, out.file_name = folder, f".{name}_"
        scene.render.filepath = png + ".tmp.png"
        bpy.ops.render.render(write_still=True)
        depth = _read_exr(tmp + "Depth.exr", h, w)
        index = np.rint(_read_exr(tmp + "Object Index.exr", h, w)).astype(np.uint16)
        np.savez_compressed(npz + ".tmp.npz", depth=depth.astype(np.float32), index=index)
        os.replace(npz + ".tmp.npz", npz)
        os.replace(png + ".tmp.png", png)
        for p in ("Depth.exr", "Object Index.exr"):
            os.remove(tmp + p)
        print(f"frame {name} {time.perf_counter() - t0:.3f}", flush=True)


def main(argv: list[str]) -> None:
    args = argv[argv.index("--") + 1 :] if "--" in argv else argv[1:]
    if len(args) != 1:
        raise SystemExit("usage: blender_worker.py SCENE.json")
    with open(args[0]) as fh:
        spec = json.load(fh)
    render_all(spec)


if __name__ == "__main__":
    main(sys.argv)
    sys.stdout.flush()
    os._exit(0)  # skip bpy's slow teardown (everything is written)
