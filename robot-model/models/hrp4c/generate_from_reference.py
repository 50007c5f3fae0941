#!/usr/bin/env python3
"""Writes hrp4c.urdf, the project's HRP-4-family model, from the published HRP-4C description.

Usage: generate_from_reference.py PATH/TO/hrp4c_description > hrp4c.urdf

The figures (masses, centres of mass, inertias, joint origins, axes, limits, sole surfaces) are
those of the HRP-4C description (BSD-3-Clause, CNRS-AIST JRL; notice in LICENSE-hrp4c beside this
file, and repeated in the generated file). What this script changes, and why:

* Meshes are replaced by primitive shapes (boxes, cylinders, a sphere) sized from the joint
  offsets, so the model loads and simulates without any mesh file.
* Face and hand joints are made fixed (docs/design.md §8): 30 actuated joints remain.
* Inertias that are not positive definite or break the triangle inequality (MuJoCo refuses them)
  are repaired: their principal moments are raised to at least 1e-6 kg m^2 and then, where one
  exceeds the sum of the other two, the two smaller ones are raised to half the largest. The
  principal axes and the mass are kept. Each repaired link is listed in a comment.
* Frames are added as fixed links: LeftFootCenter/RightFootCenter (sole centres, from the
  planar_surface entries of the rsdf files), the ankle force/torque sensor frames and the IMU
  frame.
"""
import math
import sys
import xml.etree.ElementTree as ET

FIXED = {"CHEEK_P", "EYEBROW_P", "EYELID_P", "EYE_P", "EYE_Y", "MOUTH_P", "LOWERLIP_P",
         "UPPERLIP_P", "L_HAND_J0", "L_HAND_J1", "R_HAND_J0", "R_HAND_J1"}

# Primitive shapes: link -> (kind, size, xyz). box size = full extents [m]; cylinder = (radius,
# length) along z; sphere = (radius,).
SHAPES = {
    "BODY": ("box", (0.14, 0.24, 0.16), (-0.02, 0.0, 0.08)),
    "CHEST_Y_LINK": ("box", (0.16, 0.26, 0.26), (-0.03, 0.0, 0.17)),
    "NECK_P_LINK": ("sphere", (0.09,), (0.0, 0.0, 0.08)),
    "L_SHOULDER_Y_LINK": ("cylinder", (0.035, 0.283), (0.0, 0.0, -0.1415)),
    "R_SHOULDER_Y_LINK": ("cylinder", (0.035, 0.283), (0.0, 0.0, -0.1415)),
    "L_WRIST_Y_LINK": ("cylinder", (0.03, 0.222), (0.0, 0.0, -0.111)),
    "R_WRIST_Y_LINK": ("cylinder", (0.03, 0.222), (0.0, 0.0, -0.111)),
    "L_WRIST_R_LINK": ("box", (0.05, 0.03, 0.10), (0.0, 0.0, -0.05)),
    "R_WRIST_R_LINK": ("box", (0.05, 0.03, 0.10), (0.0, 0.0, -0.05)),
    "L_HIP_P_LINK": ("cylinder", (0.05, 0.35), (0.0, -0.0095, -0.175)),
    "R_HIP_P_LINK": ("cylinder", (0.05, 0.35), (0.0, 0.0095, -0.175)),
    "L_KNEE_P_LINK": ("cylinder", (0.045, 0.341), (0.0, 0.0, -0.1705)),
    "R_KNEE_P_LINK": ("cylinder", (0.045, 0.341), (0.0, 0.0, -0.1705)),
}
SOLE_THICKNESS = 0.03  # [m] height of the foot box above the sole plane
FT_SENSOR_HEIGHT = 0.03  # [m] height of the ankle F/T sensor frame above the sole plane


def fmt(v):
    return " ".join(f"{x:.9g}" for x in v)


def eig3(m):
    """Eigen-decomposition of a symmetric 3x3 matrix by Jacobi rotations (no numpy needed)."""
    a = [row[:] for row in m]
    v = [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]
    for _ in range(100):
        p, q = max(((0, 1), (0, 2), (1, 2)), key=lambda ij: abs(a[ij[0]][ij[1]]))
        if abs(a[p][q]) < 1e-18:
            break
        theta = 0.5 * math.atan2(2 * a[p][q], a[q][q] - a[p][p])
        c, s = math.cos(theta), math.sin(theta)
        for k in range(3):
            akp, akq = a[k][p], a[k][q]
            a[k][p], a[k][q] = c * akp - s * akq, s * akp + c * akq
        for k in range(3):
            apk, aqk = a[p][k], a[q][k]
            a[p][k], a[q][k] = c * apk - s * aqk, s * apk + c * aqk
        for k in range(3):
            vkp, vkq = v[k][p], v[k][q]
            v[k][p], v[k][q] = c * vkp - s * vkq, s * vkp + c * vkq
    return [a[i][i] for i in range(3)], v


def repair_inertia(ixx, ixy, ixz, iyy, iyz, izz):
    m = [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]
    lam, v = eig3(m)
    fixed = [max(l, 1e-6) for l in lam]
    order = sorted(range(3), key=lambda i: fixed[i])
    small, mid, big = (fixed[i] for i in order)
    if big > small + mid:
        fixed[order[0]] = max(small, 0.5 * big)
        fixed[order[1]] = max(mid, 0.5 * big)
    if all(abs(f - l) <= 1e-12 for f, l in zip(fixed, lam)):
        return None
    r = [[sum(v[i][k] * fixed[k] * v[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
    return r[0][0], r[0][1], r[0][2], r[1][1], r[1][2], r[2][2]


def sole(rsdf_path, name):
    root = ET.parse(rsdf_path).getroot()
    for s in root.findall("planar_surface"):
        if s.get("name") == name:
            xyz = [float(x) for x in s.find("origin").get("xyz").split()]
            pts = [[float(x) for x in p.get("xy").split()] for p in s.find("points")]
            return s.get("link"), xyz, pts
    raise SystemExit(f"{rsdf_path}: no planar_surface {name}")


def main():
    ref = sys.argv[1]
    tree = ET.parse(f"{ref}/urdf/HRP4Cmain.urdf")
    robot = tree.getroot()
    license_text = open(f"{ref}/LICENSE").read().strip()
    out = ['<?xml version="1.0"?>', "<!--", "HRP-4-family humanoid model of the hrp4-stack project.",
           "Figures from the HRP-4C description (hrp4c_description), under this notice:", "",
           license_text.replace("--", "- -"), "",
           "Generated by generate_from_reference.py (see its docstring for every change).", "-->",
           '<robot name="hrp4c">']
    repaired = []
    for link in robot.findall("link"):
        name = link.get("name")
        out.append(f'  <link name="{name}">')
        inertial = link.find("inertial")
        if inertial is not None:
            mass = float(inertial.find("mass").get("value"))
            org = inertial.find("origin")
            i = inertial.find("inertia")
            vals = [float(i.get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")]
            fixed = repair_inertia(*vals)
            if fixed is not None:
                repaired.append(name)
                out.append(f"    <!-- inertia repaired (published: {fmt(vals)}) -->")
                vals = fixed
            out.append("    <inertial>")
            out.append(f'      <mass value="{mass:.9g}"/>')
            out.append(f'      <origin xyz="{org.get("xyz").strip()}" rpy="0 0 0"/>')
            out.append('      <inertia ixx="{:.9g}" ixy="{:.9g}" ixz="{:.9g}" iyy="{:.9g}" iyz="{:.9g}" izz="{:.9g}"/>'.format(*vals))
            out.append("    </inertial>")
        shape = SHAPES.get(name)
        if name in ("L_ANKLE_R_LINK", "R_ANKLE_R_LINK"):
            side = "Left" if name.startswith("L") else "Right"
            _, xyz, pts = sole(f"{ref}/rsdf/{name}.rsdf", f"{side}Foot")
            xs = [p[0] for p in pts]
            ys = [p[1] for p in pts]
            size = (max(xs) - min(xs), max(ys) - min(ys), SOLE_THICKNESS)
            centre = (xyz[0] + (max(xs) + min(xs)) / 2, xyz[1] + (max(ys) + min(ys)) / 2,
                      xyz[2] + SOLE_THICKNESS / 2)
            shape = ("box", size, centre)
        if shape is not None:
            kind, size, xyz = shape
            if kind == "box":
                geom = f'<box size="{fmt(size)}"/>'
            elif kind == "cylinder":
                geom = f'<cylinder radius="{size[0]:.9g}" length="{size[1]:.9g}"/>'
            else:
                geom = f'<sphere radius="{size[0]:.9g}"/>'
            for tag in ("visual", "collision"):
                out.append(f"    <{tag}>")
                out.append(f'      <origin xyz="{fmt(xyz)}" rpy="0 0 0"/>')
                out.append(f"      <geometry>{geom}</geometry>")
                out.append(f"    </{tag}>")
        out.append("  </link>")
    for joint in robot.findall("joint"):
        name = joint.get("name")
        kind = "fixed" if name in FIXED else joint.get("type")
        out.append(f'  <joint name="{name}" type="{kind}">')
        out.append(f'    <parent link="{joint.find("parent").get("link")}"/>')
        out.append(f'    <child link="{joint.find("child").get("link")}"/>')
        org = joint.find("origin")
        out.append(f'    <origin xyz="{org.get("xyz").strip()}" rpy="{org.get("rpy").strip()}"/>')
        if kind != "fixed":
            out.append(f'    <axis xyz="{joint.find("axis").get("xyz").strip()}"/>')
            lim = joint.find("limit")
            out.append('    <limit lower="{}" upper="{}" effort="{}" velocity="{}"/>'.format(
                lim.get("lower"), lim.get("upper"), lim.get("effort"), lim.get("velocity")))
        out.append("  </joint>")
    # Frames: sole centres, F/T sensors, IMU.
    for side, link in (("Left", "L_ANKLE_R_LINK"), ("Right", "R_ANKLE_R_LINK")):
        _, xyz, _ = sole(f"{ref}/rsdf/{link}.rsdf", f"{side}FootCenter")
        frames = [(f"{side}FootCenter", xyz),
                  (f"{side}FootForceSensor", (0.0, 0.0, xyz[2] + FT_SENSOR_HEIGHT))]
        for frame, pos in frames:
            out.append(f'  <link name="{frame}"/>')
            out.append(f'  <joint name="{frame}_frame" type="fixed">')
            out.append(f'    <parent link="{link}"/>')
            out.append(f'    <child link="{frame}"/>')
            out.append(f'    <origin xyz="{fmt(pos)}" rpy="0 0 0"/>')
            out.append("  </joint>")
    out.append('  <link name="Accelerometer"/>')
    out.append('  <joint name="Accelerometer_frame" type="fixed">')
    out.append('    <parent link="BODY"/>')
    out.append('    <child link="Accelerometer"/>')
    out.append('    <origin xyz="0 0 0" rpy="0 0 0"/>')
    out.append("  </joint>")
    out.append(f"  <!-- repaired inertias: {', '.join(repaired) or 'none'} -->")
    out.append("</robot>")
    print("\n".join(out))


if __name__ == "__main__":
    main()
