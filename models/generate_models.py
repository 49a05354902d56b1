"""Regenerates every generated model asset from the Python tables.

Run ``python -m shelfpick.models.generate_models`` (or ``python models/generate_models.py``) after
changing ``shelf.py``, ``items.py``, ``humanoid.py`` or the catalog; the generated files are
committed:

* ``models/shelf/shelf.sdf``
* ``models/items/<item>.sdf`` (+ ``<item>*.obj`` meshes for the cup, ring and bowl)
* ``models/humanoid/humanoid.sdf``
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from shelfpick.models import humanoid, items, shelf
from shelfpick.models.catalog import item_names
from shelfpick.models.items import composite_spatial_inertia

MODELS_DIR = Path(__file__).resolve().parent
SDF_VERSION = "1.9"


def _fmt(values: Iterable[float]) -> str:
    return " ".join(f"{float(v):.12g}" if abs(float(v)) > 1e-12 else "0" for v in values)


def pose_text(X: RigidTransform) -> str:
    """Returns the SDFormat ``x y z roll pitch yaw`` text of ``X``."""
    rpy = RollPitchYaw(X.rotation()).vector()
    return _fmt(np.concatenate([X.translation(), rpy]))


def geometry_xml(kind: str, params: tuple[float, ...] | str) -> str:
    """Returns a ``<geometry>`` element.

    Args:
        kind: ``box`` (params = full size x, y, z), ``cylinder`` (radius, length along z),
            ``sphere`` (radius,), ``capsule`` (radius, length along z) or ``mesh`` (params = uri).
        params: As above.
    """
    if kind == "box":
        inner = f"<box><size>{_fmt(params)}</size></box>"
    elif kind == "cylinder":
        inner = (
            f"<cylinder><radius>{_fmt(params[:1])}</radius>"
            f"<length>{_fmt(params[1:2])}</length></cylinder>"
        )
    elif kind == "capsule":
        inner = (
            f"<capsule><radius>{_fmt(params[:1])}</radius>"
            f"<length>{_fmt(params[1:2])}</length></capsule>"
        )
    elif kind == "sphere":
        inner = f"<sphere><radius>{_fmt(params[:1])}</radius></sphere>"
    elif kind == "mesh":
        inner = f"<mesh><uri>{params}</uri></mesh>"
    else:
        raise ValueError(f"unknown geometry kind {kind!r}")
    return f"<geometry>{inner}</geometry>"


def visual_xml(name: str, X_BG: RigidTransform, geometry: str, rgba: Iterable[float]) -> str:
    rgba = tuple(rgba)
    if len(rgba) == 3:
        rgba = rgba + (1.0,)
    return (
        f'      <visual name="{name}">\n'
        f"        <pose>{pose_text(X_BG)}</pose>\n"
        f"        {geometry}\n"
        f"        <material><diffuse>{_fmt(rgba)}</diffuse></material>\n"
        f"      </visual>\n"
    )


def collision_xml(
    name: str,
    X_BG: RigidTransform,
    geometry: str,
    mu_static: float,
    mu_dynamic: float,
    point_stiffness_N_per_m: float | None = None,
    hydroelastic: str | None = None,
    hydroelastic_modulus_Pa: float | None = None,
    hunt_crossley_dissipation_s_per_m: float | None = None,
    mesh_resolution_hint_m: float | None = None,
) -> str:
    """Returns a ``<collision>`` with Drake proximity properties.

    ``hydroelastic`` is None (point contact only), ``"rigid"`` or ``"compliant"``.
    """
    extra = []
    if point_stiffness_N_per_m is not None:
        extra.append(
            f"<drake:point_contact_stiffness>{point_stiffness_N_per_m:.6g}"
            "</drake:point_contact_stiffness>"
        )
    if hydroelastic is not None:
        if hydroelastic not in ("rigid", "compliant"):
            raise ValueError(f"hydroelastic must be rigid or compliant, got {hydroelastic!r}")
        extra.append(f"<drake:{hydroelastic}_hydroelastic/>")
    if hydroelastic_modulus_Pa is not None:
        extra.append(
            f"<drake:hydroelastic_modulus>{hydroelastic_modulus_Pa:.6g}"
            "</drake:hydroelastic_modulus>"
        )
    if hunt_crossley_dissipation_s_per_m is not None:
        extra.append(
            f"<drake:hunt_crossley_dissipation>{hunt_crossley_dissipation_s_per_m:.6g}"
            "</drake:hunt_crossley_dissipation>"
        )
    if mesh_resolution_hint_m is not None:
        extra.append(
            f"<drake:mesh_resolution_hint>{mesh_resolution_hint_m:.6g}</drake:mesh_resolution_hint>"
        )
    stiffness = "".join(f"\n          {line}" for line in extra)
    return (
        f'      <collision name="{name}">\n'
        f"        <pose>{pose_text(X_BG)}</pose>\n"
        f"        {geometry}\n"
        f"        <drake:proximity_properties>\n"
        f"          <drake:mu_static>{mu_static:.6g}</drake:mu_static>\n"
        f"          <drake:mu_dynamic>{mu_dynamic:.6g}</drake:mu_dynamic>{stiffness}\n"
        f"        </drake:proximity_properties>\n"
        f"      </collision>\n"
    )


def inertial_xml(mass_kg: float, p_BoBcm_B: np.ndarray, I_BBcm_B: np.ndarray) -> str:
    """Returns an ``<inertial>`` element: mass, center of mass, inertia about it (body axes)."""
    I_ = np.asarray(I_BBcm_B)
    return (
        "      <inertial>\n"
        f"        <pose>{_fmt(p_BoBcm_B)} 0 0 0</pose>\n"
        f"        <mass>{mass_kg:.6g}</mass>\n"
        "        <inertia>"
        f"<ixx>{I_[0, 0]:.6g}</ixx><ixy>{I_[0, 1]:.6g}</ixy><ixz>{I_[0, 2]:.6g}</ixz>"
        f"<iyy>{I_[1, 1]:.6g}</iyy><iyz>{I_[1, 2]:.6g}</iyz><izz>{I_[2, 2]:.6g}</izz>"
        "</inertia>\n"
        "      </inertial>\n"
    )


def sdf_document(model_name: str, body: str, comment: str) -> str:
    return (
        '<?xml version="1.0"?>\n'
        f"<!-- GENERATED by models/generate_models.py: {comment} Do not edit by hand. -->\n"
        f'<sdf version="{SDF_VERSION}" xmlns:drake="http://drake.mit.edu">\n'
        f'  <model name="{model_name}">\n'
        f"{body}"
        "  </model>\n"
        "</sdf>\n"
    )


def box_inertia_about_center(mass_kg: float, size_m: np.ndarray) -> np.ndarray:
    x, y, z = size_m
    return mass_kg / 12 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])


# ----------------------------------------------------------------------------------------------
# Shelf.


def shelf_sdf() -> str:
    lines = []
    structure = shelf.shelf_boxes()
    lower = np.min([b.lower_m for b in structure], axis=0)
    upper = np.max([b.upper_m for b in structure], axis=0)
    lines.append(
        inertial_xml(
            shelf.SHELF_MASS_KG,
            (lower + upper) / 2,
            box_inertia_about_center(shelf.SHELF_MASS_KG, upper - lower),
        )
    )
    for box in structure + shelf.checkerboard_boxes():
        X = RigidTransform(box.center_m)
        geometry = geometry_xml("box", tuple(box.size_m))
        lines.append(visual_xml(f"{box.name}_visual", X, geometry, box.rgba))
        if box.collision:
            lines.append(
                collision_xml(
                    f"{box.name}_collision",
                    X,
                    geometry,
                    shelf.SHELF_FRICTION_MU,
                    shelf.SHELF_FRICTION_MU,
                    shelf.POINT_CONTACT_STIFFNESS_N_PER_M,
                    hydroelastic="rigid",
                )
            )
    body = f'    <link name="{shelf.SHELF_BODY_NAME}">\n' + "".join(lines) + "    </link>\n"
    return sdf_document(shelf.SHELF_MODEL_NAME, body, "Kiva pod (APC 2016) from models/shelf.py.")


def write_shelf() -> list[Path]:
    path = MODELS_DIR / "shelf" / "shelf.sdf"
    path.parent.mkdir(exist_ok=True)
    path.write_text(shelf_sdf())
    return [path]


# ----------------------------------------------------------------------------------------------
# Items.


def revolved_profile_obj(profile: Iterable[tuple[float, float]], segments: int = 48) -> str:
    """Returns OBJ text of the surface swept by revolving an (r, z) polyline about the z axis.

    Each profile segment's outward normal is (dz, -dr) in the (r, z) plane: traverse the profile
    so that the solid lies on the segment's left (e.g. bottom outward, up the outer wall, across
    the rim, down the inner wall).
    """
    profile = [(float(r), float(z)) for r, z in profile]
    vertices: list[np.ndarray] = []
    normals: list[np.ndarray] = []
    faces: list[tuple[tuple[int, int], ...]] = []
    angles = np.linspace(0.0, 2 * np.pi, segments + 1)[:-1]
    for (r1, z1), (r2, z2) in zip(profile[:-1], profile[1:], strict=True):
        n_rz = np.array([z2 - z1, -(r2 - r1)])
        n_rz /= np.linalg.norm(n_rz)
        base = len(vertices)
        for theta in angles:
            c, s = np.cos(theta), np.sin(theta)
            vertices.append(np.array([r1 * c, r1 * s, z1]))
            vertices.append(np.array([r2 * c, r2 * s, z2]))
            normals.append(np.array([n_rz[0] * c, n_rz[0] * s, n_rz[1]]))
        for k in range(segments):
            k1 = (k + 1) % segments
            a, b = base + 2 * k, base + 2 * k + 1
            c_, d = base + 2 * k1, base + 2 * k1 + 1
            for tri in ((a, c_, d), (a, d, b)):
                p0, p1, p2 = (vertices[i] for i in tri)
                cross = np.cross(p1 - p0, p2 - p0)
                if np.linalg.norm(cross) < 1e-14:
                    continue  # degenerate triangle at the axis
                mid_normal = normals[base // 2 + k] + normals[base // 2 + k1]
                if np.dot(cross, mid_normal) < 0:
                    tri = (tri[0], tri[2], tri[1])
                faces.append(tuple((i, base // 2 + (i - base) // 2 % segments) for i in tri))
    lines = ["# GENERATED by models/generate_models.py (revolved profile)."]
    lines += [f"v {_fmt(v)}" for v in vertices]
    lines += [f"vn {_fmt(n)}" for n in normals]
    lines += ["f " + " ".join(f"{v + 1}//{n + 1}" for v, n in face) for face in faces]
    return "\n".join(lines) + "\n"


def item_sdf(name: str) -> tuple[str, dict[str, str]]:
    """Returns (SDF text, {mesh file name: OBJ text}) of one catalog item."""
    M_BBo_B = items.item_spatial_inertia(name)
    mass = M_BBo_B.get_mass()
    p_BoBcm_B = M_BBo_B.get_com()
    I_BBcm_B = M_BBo_B.Shift(p_BoBcm_B).CalcRotationalInertia().CopyToFullMatrix3()
    lines = [inertial_xml(mass, p_BoBcm_B, I_BBcm_B)]
    meshes: dict[str, str] = {}
    for index, primitive in enumerate(items.item_primitives(name)):
        if primitive.kind == "mesh":
            suffix, profile = primitive.mesh
            file_name = f"{name}{suffix}.obj"
            meshes[file_name] = revolved_profile_obj(profile)
            geometry = geometry_xml("mesh", file_name)
        else:
            geometry = geometry_xml(primitive.kind, primitive.params)
        if primitive.visual:
            lines.append(visual_xml(f"visual_{index}", primitive.X_BG, geometry, primitive.rgb))
        if primitive.collision:
            lines.append(
                collision_xml(
                    f"collision_{index}",
                    primitive.X_BG,
                    geometry,
                    items.ITEM_MU_STATIC,
                    items.ITEM_MU_DYNAMIC,
                    items.ITEM_POINT_CONTACT_STIFFNESS_N_PER_M,
                    hydroelastic="compliant",
                    hydroelastic_modulus_Pa=items.ITEM_HYDROELASTIC_MODULUS_PA,
                    hunt_crossley_dissipation_s_per_m=items.ITEM_HUNT_CROSSLEY_DISSIPATION_S_PER_M,
                    mesh_resolution_hint_m=items.ITEM_MESH_RESOLUTION_HINT_M
                    if primitive.kind in ("cylinder", "sphere")
                    else None,
                )
            )
    body = f'    <link name="{items.ITEM_BODY_NAME}">\n' + "".join(lines) + "    </link>\n"
    return sdf_document(name, body, "APC 2016 item stand-in from models/items.py."), meshes


def write_items() -> list[Path]:
    directory = MODELS_DIR / "items"
    directory.mkdir(exist_ok=True)
    written = []
    for name in item_names():
        text, meshes = item_sdf(name)
        path = directory / f"{name}.sdf"
        path.write_text(text)
        written.append(path)
        for file_name, obj in meshes.items():
            (directory / file_name).write_text(obj)
            written.append(directory / file_name)
    return written


# ----------------------------------------------------------------------------------------------
# Humanoid.


def humanoid_sdf() -> str:
    parents = {joint.child: joint for joint in humanoid.JOINTS}
    parts = []
    for link in humanoid.LINKS:
        joint = parents[link.name]
        relative_to = "__model__" if joint.parent == "world" else joint.parent
        parts.append(f'    <link name="{link.name}">\n')
        parts.append(
            f'      <pose relative_to="{relative_to}">'
            f"{pose_text(humanoid.joint_pose_in_parent(joint))}</pose>\n"
        )
        M_BBo_B = composite_spatial_inertia(list(link.geometry), link.mass_kg)
        p_BoBcm_B = M_BBo_B.get_com()
        I_BBcm_B = M_BBo_B.Shift(p_BoBcm_B).CalcRotationalInertia().CopyToFullMatrix3()
        parts.append(inertial_xml(link.mass_kg, p_BoBcm_B, I_BBcm_B))
        for index, primitive in enumerate(link.geometry):
            geometry = geometry_xml(primitive.kind, primitive.params)
            parts.append(visual_xml(f"visual_{index}", primitive.X_BG, geometry, primitive.rgb))
            if primitive.collision:
                parts.append(
                    collision_xml(
                        f"collision_{index}",
                        primitive.X_BG,
                        geometry,
                        link.mu,
                        link.mu,
                        hydroelastic="rigid",
                        mesh_resolution_hint_m=0.02 if primitive.kind != "box" else None,
                    )
                )
        parts.append("    </link>\n")
    for joint in humanoid.JOINTS:
        parts.append(
            f'    <joint name="{joint.name}" type="{joint.kind}">\n'
            f"      <parent>{joint.parent}</parent>\n"
            f"      <child>{joint.child}</child>\n"
            f"      <axis>\n"
            f"        <xyz>{_fmt(joint.axis)}</xyz>\n"
            f"        <limit><lower>{joint.lower:.6g}</lower><upper>{joint.upper:.6g}</upper>"
            f"<effort>{joint.effort:.6g}</effort><velocity>{joint.velocity:.6g}</velocity></limit>\n"
            f"        <dynamics><damping>0</damping></dynamics>\n"
            f"      </axis>\n"
            f'      <drake:controller_gains p="{joint.kp:.6g}" d="{joint.kd:.6g}"/>\n'
            f"    </joint>\n"
        )
    for frame in humanoid.FRAMES:
        X = RigidTransform(RollPitchYaw(*frame.rpy), np.asarray(frame.xyz, float))
        parts.append(
            f'    <frame name="{frame.name}" attached_to="{frame.link}">\n'
            f'      <pose relative_to="{frame.link}">{pose_text(X)}</pose>\n'
            f"    </frame>\n"
        )
    # Robot-robot collisions are all filtered.
    members = "".join(
        f"      <drake:member>{link.name}</drake:member>\n" for link in humanoid.LINKS
    )
    parts.append(
        '    <drake:collision_filter_group name="humanoid_all">\n'
        f"{members}"
        "      <drake:ignored_collision_filter_group>humanoid_all"
        "</drake:ignored_collision_filter_group>\n"
        "    </drake:collision_filter_group>\n"
    )
    return sdf_document(
        humanoid.HUMANOID_MODEL_NAME, "".join(parts), "HRP-2-like humanoid from models/humanoid.py."
    )


def write_humanoid() -> list[Path]:
    path = MODELS_DIR / "humanoid" / "humanoid.sdf"
    path.parent.mkdir(exist_ok=True)
    path.write_text(humanoid_sdf())
    return [path]


# ----------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--only", choices=("shelf", "items", "humanoid"), help="regenerate one kind of asset"
    )
    args = parser.parse_args(argv)
    writers = {"shelf": write_shelf, "items": write_items, "humanoid": write_humanoid}
    for name, writer in writers.items():
        if args.only in (None, name):
            paths = writer()
            print(f"{name}: wrote {len(paths)} files under {paths[0].parent}")


if __name__ == "__main__":
    main()
