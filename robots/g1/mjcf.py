#!/usr/bin/env python3
"""Derives robots/g1/g1_12dof.xml, the bench's MuJoCo G1, from Unitree's g1_12dof.xml (the model
Unitree's walking policy was trained and deployed on, unitree_rl_gym).

Kept verbatim: the body tree and names, every inertial (masses, centres of mass, principal
inertias and their frames), joint names, axes, ranges and force ranges, the joint defaults
(damping, armature, friction loss), the four contact spheres under each foot, the primitive
geoms, the actuators. Changed: the robot does not collide with itself (see below). Replaced: every mesh geom by one box, the mesh's bounding box in the mesh
frame placed by the geom's own pos and quat, so the model needs no mesh files; a mesh drawn twice
(once visual-only, once for contacts) becomes one box that does both. The torso mesh the upstream
file names (torso_link_23dof_rev_1_0.STL) is missing from Unitree's repository: its box is that of
torso_link_rev_1_0.STL at (-0.0039635, 0, 0.044), the torso's place in the 29-DoF model; the pelvis's
inertial is explicit, so only the torso's collision shape depends on it. Run once by hand:

    python3 robots/g1/mjcf.py ../shared/assets/unitree_g1_locomotion/g1_12dof.xml \
        ../shared/assets/unitree_g1/meshes > robots/g1/g1_12dof.xml
"""
import math
import os
import sys
import xml.etree.ElementTree as ET

from simplify import stl_bounds

MISSING_TORSO = "torso_link_23dof_rev_1_0.STL"
TORSO_STANDIN = ("torso_link_rev_1_0.STL", (-0.0039635, 0.0, 0.044))


def rotate(q, v):
    w, x, y, z = q
    # v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    ux = (y * v[2] - z * v[1], z * v[0] - x * v[2], x * v[1] - y * v[0])
    uux = (y * ux[2] - z * ux[1], z * ux[0] - x * ux[2], x * ux[1] - y * ux[0])
    return tuple(v[k] + 2 * w * ux[k] + 2 * uux[k] for k in range(3))


def floats(text, default):
    return tuple(float(t) for t in text.split()) if text else default


def main():
    src, meshdir = sys.argv[1], sys.argv[2]
    tree = ET.parse(src)
    root = tree.getroot()
    meshes = {m.get("name"): m.get("file") for m in root.iter("mesh")}
    root.find("compiler").attrib.pop("meshdir", None)
    asset = root.find("asset")
    root.remove(asset)
    for body in root.iter("body"):
        seen = {}
        for geom in list(body.findall("geom")):
            if geom.get("type") != "mesh":
                continue
            name = geom.get("mesh")
            key = (name, geom.get("pos"), geom.get("quat"))
            visual_only = geom.get("contype") == "0"
            if key in seen:
                # The second drawing of the same mesh: keep one box, colliding if either did.
                if not visual_only:
                    for a in ("contype", "conaffinity", "group", "density"):
                        seen[key].attrib.pop(a, None)
                body.remove(geom)
                continue
            seen[key] = geom
            file, offset = meshes[name], (0.0, 0.0, 0.0)
            if file == MISSING_TORSO:
                file, offset = TORSO_STANDIN
            lo, hi = stl_bounds(os.path.join(meshdir, file))
            pos = floats(geom.get("pos"), (0.0, 0.0, 0.0))
            quat = floats(geom.get("quat"), (1.0, 0.0, 0.0, 0.0))
            n = math.sqrt(sum(c * c for c in quat))
            quat = tuple(c / n for c in quat)
            centre_mesh = tuple(offset[k] + (lo[k] + hi[k]) / 2 for k in range(3))
            centre = tuple(pos[k] + c for k, c in enumerate(rotate(quat, centre_mesh)))
            half = tuple(max(hi[k] - lo[k], 0.005) / 2 for k in range(3))
            del geom.attrib["mesh"]
            geom.set("type", "box")
            geom.set("size", " ".join(f"{h:.5f}" for h in half))
            geom.set("pos", " ".join(f"{c:.6g}" for c in centre))
            if geom.get("quat") is None:
                geom.attrib.pop("quat", None)
            geom.set("name", f"{body.get('name')}_{name}")
    # No self-collision: each colliding geom of the robot has contype 2 and conaffinity 1, so two
    # robot geoms never collide ((2 & 1) | (2 & 1) = 0) while the floor and the scene's geoms
    # (MuJoCo's default 1 and 1) collide with all of them. The boxes are larger than the meshes'
    # convex hulls and overlap at the hips in the standing pose, where the hulls do not.
    for geom in root.iter("geom"):
        if geom.get("contype") != "0":
            geom.set("contype", "2")
            geom.set("conaffinity", "1")
    root.set("model", "egonav_g1_12dof")
    ET.indent(tree, "  ")
    sys.stdout.write(
        "<!-- EgoNav bench G1 (12 DoF, upper body rigid) for MuJoCo: boxes instead of meshes.\n"
        "     Derived by robots/g1/mjcf.py from Unitree's g1_12dof.xml\n"
        "     (https://github.com/unitreerobotics/unitree_rl_gym, BSD 3-Clause,\n"
        "     Copyright (c) 2016-2023 HangZhou YuShu TECHNOLOGY CO.,LTD. (\"Unitree Robotics\")).\n"
        "     Bodies, inertials, joints, limits, foot contacts and actuators are Unitree's. -->\n"
    )
    sys.stdout.write(ET.tostring(root, encoding="unicode"))
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
