"""A user's URDF is checked with yourdfpy before Pinocchio reads it (:mod:`biped_oc.description`):
hostile URDFs, each edited from the shipped one, are refused with a ModelError that names the
offending link or joint; the shipped URDFs pass."""

from __future__ import annotations

import re

import pytest

from biped_oc import Biped, ModelError
from biped_oc.description import check_urdf
from biped_oc.model import urdf_dir

SHIPPED = (urdf_dir() / "five_link_biped.urdf").read_text()
INERTIA0 = '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'


def edit(old: str, new: str, text: str = SHIPPED, count: int = 1) -> str:
    assert old in text, f"the shipped URDF changed: {old!r} not found (update these hostile URDFs)"
    return text.replace(old, new, count)


def link_inertial(name: str) -> re.Match:
    m = re.search(rf'<link name="{name}">\s*(<inertial>.*?</inertial>)', SHIPPED, flags=re.S)
    assert m, f"the shipped URDF changed: no inertial of link {name!r}"
    return m


def without_inertial(name: str) -> str:
    m = link_inertial(name)
    return SHIPPED[: m.start(1)] + SHIPPED[m.end(1):]


def with_mass(name: str, mass: str) -> str:
    m = link_inertial(name)
    return SHIPPED[: m.start(1)] + re.sub(r'<mass value="[^"]*"/>', f'<mass value="{mass}"/>', m.group(1)) + SHIPPED[m.end(1):]


HOSTILE = {
    "not_xml": ("this is not xml <<<", r"cannot load .*not well-formed XML \(syntax error: line 1"),
    "not_a_robot": ('<?xml version="1.0"?><html><body/></html>', r"cannot load .*not a URDF document"),
    "joint_without_name": (edit('<joint name="q1_stance_knee" type="revolute">', '<joint type="revolute">'),
                           r"lacks its required attribute 'name'"),
    "unknown_child_link": (edit('<child link="stance_thigh"/>', '<child link="stance_thighh"/>'),
                           r"joint 'q1_stance_knee' names link 'stance_thighh', which the URDF does not define"),
    "unknown_parent_link": (edit('<parent link="torso"/><child link="swing_thigh"/>',
                                 '<parent link="chest"/><child link="swing_thigh"/>'),
                            r"joint 'q3_swing_hip' names link 'chest'"),
    "two_parents": (edit('<child link="swing_thigh"/>', '<child link="torso"/>'),
                    r"link 'torso' is the child of two joints, 'q2_stance_hip' and 'q3_swing_hip'"),
    "loop": (edit('<parent link="stance_foot"/><child link="stance_shin"/>',
                  '<parent link="swing_shin"/><child link="stance_shin"/>'),
             r"joints \['q0_stance_ankle', 'q1_stance_knee', 'q2_stance_hip', 'q3_swing_hip', 'q4_swing_knee'\] close a loop"),
    "missing_inertial": (without_inertial("swing_shin"),
                         r"link 'swing_shin' \(moved by joint 'q4_swing_knee'\) has no <inertial> element"),
    "zero_mass": (with_mass("stance_thigh", "0.0"), r"link 'stance_thigh' \(moved by joint 'q1_stance_knee'\) has mass 0"),
    "negative_mass": (with_mass("torso", "-10.0"), r"link 'torso' .* has mass -10"),
    "negative_inertia": (edit(INERTIA0, INERTIA0.replace('iyy="0"', 'iyy="-0.5"')),
                         r"link 'stance_shin' .* negative or non-finite inertia"),
    "prismatic": (edit('<joint name="q4_swing_knee" type="revolute">', '<joint name="q4_swing_knee" type="prismatic">'),
                  r"joint 'q4_swing_knee' is prismatic; every joint must be revolute"),
    "wrong_axis": (edit('<axis xyz="0 1 0"/>', '<axis xyz="1 0 0"/>'), r"joint 'q0_stance_ankle' turns about axis \[1.0, 0.0, 0.0\]"),
    "branch": (edit('<link name="swing_foot">', '<link name="tail"><inertial><mass value="1"/>' + INERTIA0 + '</inertial></link>'
                    '<joint name="tail_joint" type="revolute"><parent link="torso"/><child link="tail"/><axis xyz="0 1 0"/>'
                    '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>\n  <link name="swing_foot">',
                    edit('<joint name="q4_swing_knee" type="revolute">', '<joint name="q4_swing_knee" type="fixed">')),
               r"link 'torso' has 2 moving children \(joints \['q3_swing_hip', 'tail_joint'\]\): the chain must be serial"),
    "four_joints": (edit('<joint name="q4_swing_knee" type="revolute">', '<joint name="q4_swing_knee" type="fixed">'),
                    r"expected 5 movable joints .* has 4 movable joints: \['q0_stance_ankle'"),
}


@pytest.fixture(scope="module")
def hostile_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("urdf")
    for name, (text, _) in HOSTILE.items():
        (d / f"{name}.urdf").write_text(text)
    return d


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_a_hostile_urdf_is_refused_naming_the_part(hostile_dir, name):
    path = hostile_dir / f"{name}.urdf"
    with pytest.raises(ModelError, match=HOSTILE[name][1]):
        check_urdf(path)
    with pytest.raises(ModelError, match=HOSTILE[name][1]):  # Biped runs the check before Pinocchio reads it
        Biped.from_urdf(path)


@pytest.mark.parametrize("path", sorted(urdf_dir().glob("*.urdf")), ids=lambda p: p.name)
def test_the_shipped_urdfs_pass(path):
    check_urdf(path)


def test_a_copy_of_the_shipped_urdf_passes_and_loads(tmp_path):
    """The check runs on a user's file (not one of the shipped ones) and lets a good one through."""
    path = tmp_path / "mine.urdf"
    path.write_text(SHIPPED)
    check_urdf(path)
    assert Biped.from_urdf(path).digest() == Biped.default().digest()
