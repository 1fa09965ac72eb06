#!/usr/bin/env python3
"""Derives robots/g1/g1_29dof.urdf from Unitree's official g1_29dof_rev_1_0.urdf.

Kept verbatim: link names, inertials (masses, centres of mass, inertia tensors), joint names,
types, origins, axes and limits. Replaced: every mesh (visual and collision) by one box, the
mesh's axis-aligned bounding box in its link frame, so the model needs no mesh files. Frame-only
links stay frame-only. Run once by hand:

    python3 robots/g1/simplify.py ../shared/assets/unitree_g1/g1_29dof_rev_1_0.urdf > robots/g1/g1_29dof.urdf
"""
import os
import struct
import sys
import xml.etree.ElementTree as ET


def stl_bounds(path):
    data = open(path, "rb").read()
    n = struct.unpack_from("<I", data, 80)[0] if len(data) >= 84 else -1
    pts = []
    if len(data) == 84 + 50 * n:
        for i in range(n):
            vals = struct.unpack_from("<12f", data, 84 + 50 * i)
            pts += [vals[3:6], vals[6:9], vals[9:12]]
    else:
        for line in data.decode().splitlines():
            w = line.split()
            if w and w[0] == "vertex":
                pts.append(tuple(map(float, w[1:4])))
    lo = [min(p[k] for p in pts) for k in range(3)]
    hi = [max(p[k] for p in pts) for k in range(3)]
    return lo, hi


def main():
    src = sys.argv[1]
    base = os.path.dirname(src)
    tree = ET.parse(src)
    robot = tree.getroot()
    for child in list(robot):
        if child.tag == "mujoco":
            robot.remove(child)
    for link in robot.iter("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                geom = el.find("geometry")
                mesh = geom.find("mesh")
                if mesh is None:
                    continue
                lo, hi = stl_bounds(os.path.join(base, mesh.get("filename")))
                origin = el.find("origin")
                xyz = [float(v) for v in origin.get("xyz").split()] if origin is not None else [0, 0, 0]
                rpy = origin.get("rpy") if origin is not None else "0 0 0"
                if rpy.split() != ["0", "0", "0"]:
                    raise SystemExit(f"{link.get('name')}: rotated mesh origin not handled")
                centre = [xyz[k] + (lo[k] + hi[k]) / 2 for k in range(3)]
                size = [max(hi[k] - lo[k], 0.005) for k in range(3)]
                geom.remove(mesh)
                ET.SubElement(geom, "box", size=" ".join(f"{s:.4f}" for s in size))
                if origin is None:
                    origin = ET.SubElement(el, "origin")
                origin.set("xyz", " ".join(f"{c:.4f}" for c in centre))
                origin.set("rpy", "0 0 0")
                mat = el.find("material")
                if mat is not None and mat.find("color") is None:
                    colour = {"dark": "0.2 0.2 0.2 1", "white": "0.7 0.7 0.7 1"}.get(mat.get("name"), "0.5 0.5 0.5 1")
                    ET.SubElement(mat, "color", rgba=colour)
    robot.set("name", "egonav_g1_29dof")
    ET.indent(tree, "  ")
    sys.stdout.write(
        "<?xml version=\"1.0\"?>\n"
        "<!-- EgoNav bench G1 (29 DoF), simplified: boxes instead of meshes.\n"
        "     Derived by robots/g1/simplify.py from Unitree's g1_29dof_rev_1_0.urdf\n"
        "     (https://github.com/unitreerobotics/unitree_ros, BSD 3-Clause,\n"
        "     Copyright (c) 2016-2022 HangZhou YuShu TECHNOLOGY CO.,LTD. (\"Unitree Robotics\")).\n"
        "     Kinematics, limits and inertials are Unitree's; see robots/g1/README.md. -->\n"
    )
    sys.stdout.write(ET.tostring(robot, encoding="unicode"))
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
