"""Flexible links declared in the URDF (issue 20, item 3): ``<flexpin:beam>`` elements.

The tagged arm is checked against an independent build — the same URDF with its elements
stripped, plus the beams as a dict — and the other URDF tools against the untagged file."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

import flexpin
from flexpin.errors import InputError
from flexpin.model.fine_model import RESIDUAL_MASS_RTOL
from flexpin.model.urdf_tags import NAMESPACE, read_beam_tags, tagged_links

REPO = Path(__file__).resolve().parents[2]
TAGGED = REPO / "urdf" / "srms.urdf"
_ELEMENT = re.compile(r"\s*<flexpin:beam\b[^>]*/>", re.S)


def _untag(text: str) -> str:
    """The URDF without its flexpin elements and namespace declaration (what the file was before)."""
    return _ELEMENT.sub("", text).replace(f' xmlns:flexpin="{NAMESPACE}"', "")


@pytest.fixture(scope="module")
def untagged(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("urdf") / "srms_untagged.urdf"
    p.write_text(_untag(TAGGED.read_text()))
    return p


def _write(tmp_path: Path, text: str, name: str = "arm.urdf") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _link2_tag(text: str, new: str) -> str:
    """Replace link2's element by ``new`` (a string of attributes, or a whole replacement)."""
    m = _ELEMENT.search(text)
    assert m is not None and "25.0782" in m.group(0)
    return text[: m.start()] + new + text[m.end() :]


def _assert_same_mass_matrix(a, b, rng, n=5, scale=0.3):
    assert a.nq == b.nq
    for _ in range(n):
        q = rng.normal(size=a.nq) * scale
        Ma, Mb = a.mass_matrix(q), b.mass_matrix(q)
        np.testing.assert_allclose(Ma, Mb, rtol=0, atol=1e-12 * np.abs(Mb).max())


# ---------------------------------------------------------------------------- the SRMS file
def test_srms_tags_are_the_spec_booms():
    """The generator writes srms_beams() (SPEC §4); the lengths come from the joint offsets."""
    assert read_beam_tags(TAGGED) == flexpin.srms_beams()
    assert tagged_links(TAGGED) == ["link2", "link3"]


def test_srms_is_the_dict_built_arm(untagged, rng):
    """srms() (tags) against the untagged file plus srms_beams() as a dict: M(q), K, D, frequencies."""
    ref = flexpin.FlexibleArm.from_urdf(untagged, "ee", flexpin.srms_beams(), flexpin.Payload.paper())
    for arm in (
        flexpin.srms(payload=flexpin.Payload.paper()),
        flexpin.FlexibleArm.from_urdf(TAGGED, payload=flexpin.Payload.paper()),
    ):
        assert [lk.name for lk in arm.links] == ["link2", "link3"] and arm.nq == 18
        _assert_same_mass_matrix(arm, ref, rng)
        np.testing.assert_array_equal(arm.stiffness, ref.stiffness)
        np.testing.assert_array_equal(arm.damping, ref.damping)
        fa, fr = arm.cantilever_frequencies(), ref.cantilever_frequencies()
        for k in fr:
            np.testing.assert_allclose(fa[k], fr[k], rtol=1e-14)
        fa, fr = arm.cantilever_frequencies(assembled=True), ref.cantilever_frequencies(assembled=True)
        for k in fr:
            np.testing.assert_allclose(fa[k], fr[k], rtol=1e-12)


def test_srms_keyword_overrides(untagged, rng):
    d = flexpin.srms(damping_ratio=0.01)
    assert {lk.name: lk.beam for lk in d.links} == flexpin.srms_beams(damping_ratio=0.01)
    ref = flexpin.FlexibleArm.from_urdf(untagged, "ee", flexpin.srms_beams(damping_ratio=0.01))
    np.testing.assert_allclose(d.damping, ref.damping, rtol=1e-15, atol=0)
    assert flexpin.srms(stretch=False, torsion=False).nq == 6 + 2 * 4
    assert flexpin.srms(flexible=False).nq == 6
    with pytest.raises(InputError, match=r"^srms: unknown Beam field\(s\) \['damping'\]"):
        flexpin.srms(damping=0.01)


def test_arm_description_round_trip_ignores_tags():
    """A description lists every flexible link; a rigid one stays rigid on a tagged file."""
    rigid = flexpin.srms(flexible=False)
    assert flexpin.arm_from_description(rigid.describe()).nq == 6
    one = flexpin.FlexibleArm.from_urdf(TAGGED, flexible={"link3": None})
    back = flexpin.arm_from_description(one.describe())
    assert [lk.name for lk in back.links] == ["link2"]


# ---------------------------------------------------------------------------- other URDF tools
def test_pinocchio_reads_the_tagged_file_as_the_untagged_one(untagged):
    a, b = pin.buildModelFromUrdf(str(TAGGED)), pin.buildModelFromUrdf(str(untagged))
    assert a.njoints == b.njoints and list(a.names) == list(b.names)
    assert [f.name for f in a.frames] == [f.name for f in b.frames]
    for j in range(a.njoints):
        np.testing.assert_array_equal(a.jointPlacements[j].homogeneous, b.jointPlacements[j].homogeneous)
        np.testing.assert_array_equal(a.inertias[j].matrix(), b.inertias[j].matrix())
    for fa, fb in zip(a.frames, b.frames):
        np.testing.assert_array_equal(fa.placement.homogeneous, fb.placement.homogeneous)


def test_yourdfpy_reads_the_tagged_file_as_the_untagged_one(untagged):
    kw = dict(build_scene_graph=False, load_meshes=False)
    a, b = yourdfpy.URDF.load(str(TAGGED), **kw), yourdfpy.URDF.load(str(untagged), **kw)
    assert a.validate()
    assert list(a.link_map) == list(b.link_map) and list(a.joint_map) == list(b.joint_map)
    for n, la in a.link_map.items():
        lb = b.link_map[n]
        if la.inertial is None:
            assert lb.inertial is None
            continue
        assert la.inertial.mass == lb.inertial.mass
        np.testing.assert_array_equal(la.inertial.origin, lb.inertial.origin)
        np.testing.assert_array_equal(la.inertial.inertia, lb.inertial.inertia)
    for n, ja in a.joint_map.items():
        jb = b.joint_map[n]
        np.testing.assert_array_equal(ja.origin, jb.origin)
        assert ja.type == jb.type and (ja.axis is None or np.array_equal(ja.axis, jb.axis))


# ---------------------------------------------------------------------------- flexible= over tags
def test_flexible_argument_overrides_tags_per_link(untagged):
    beams = flexpin.srms_beams()
    names = lambda arm: [lk.name for lk in arm.links]  # noqa: E731
    assert names(flexpin.FlexibleArm.from_urdf(TAGGED)) == ["link2", "link3"]
    assert names(flexpin.FlexibleArm.from_urdf(TAGGED, flexible={})) == ["link2", "link3"]  # no override
    assert names(flexpin.FlexibleArm.from_urdf(TAGGED, flexible=True)) == ["link2", "link3"]
    assert flexpin.FlexibleArm.from_urdf(TAGGED, flexible=False).nq == 6  # the rigid arm
    assert names(flexpin.FlexibleArm.from_urdf(TAGGED, flexible={"link2": None})) == ["link3"]
    assert names(flexpin.FlexibleArm.from_urdf(TAGGED, flexible={"link3": beams["link3"]}, tags=False)) == ["link3"]
    soft = dataclasses.replace(beams["link2"], EI_y=1e5, n_bending=1)
    arm = flexpin.FlexibleArm.from_urdf(TAGGED, flexible={"link2": soft})
    assert {lk.name: lk.beam for lk in arm.links} == {"link2": soft, "link3": beams["link3"]}
    assert arm.nq == 6 + 4 + 6
    with pytest.raises(InputError, match=r"^flexible\['link9'\]: no link named 'link9'"):
        flexpin.FlexibleArm.from_urdf(TAGGED, flexible={"link9": None})
    with pytest.raises(InputError, match=r"^flexible: expected a dict"):
        flexpin.FlexibleArm.from_urdf(TAGGED, flexible=[soft])
    # the tagged file loaded rigid is the untagged file's rigid model
    rq = np.linspace(-0.5, 0.5, 6)
    np.testing.assert_array_equal(
        flexpin.FlexibleArm.from_urdf(TAGGED, flexible=False).mass_matrix(rq),
        flexpin.FlexibleArm.from_urdf(untagged).mass_matrix(rq),
    )


def test_tag_on_an_untagged_link_and_length_attribute(tmp_path, rng, untagged):
    """A tag with length= (agreeing), on link3 only, of a file that declares the namespace on a
    child element: the dict-built arm is the same."""
    text = TAGGED.read_text()
    tag = list(_ELEMENT.finditer(text))[1].group(0).strip()
    tag = tag.replace("<flexpin:beam ", f'<flexpin:beam xmlns:flexpin="{NAMESPACE}" length="7.06" ')
    text = _untag(text)
    i = text.index("</link>", text.index('<link name="link3">'))
    p = _write(tmp_path, text[:i] + "  " + tag + "\n  " + text[i:])
    arm = flexpin.FlexibleArm.from_urdf(p)
    assert [lk.name for lk in arm.links] == ["link3"]
    ref = flexpin.FlexibleArm.from_urdf(untagged, flexible={"link3": flexpin.srms_beams()["link3"]})
    _assert_same_mass_matrix(arm, ref, rng)


# ---------------------------------------------------------------------------- malformed tags
_GOOD = 'rho_A="25.0782" EI_y="4.6e6" EI_z="4.6e6" EA="3.2e9" rho_J="0.072" GJ="2.3e6"'


def _with_attrs(attrs: str) -> str:
    return f"\n    <flexpin:beam {attrs}/>"


BAD = [
    (_GOOD.replace('EI_y="4.6e6" ', ""), r"link 'link2', <flexpin:beam> EI_y: missing; a beam needs rho_A, EI_y"),
    (_GOOD.replace('GJ="2.3e6"', ""), r"link 'link2', <flexpin:beam> GJ: missing"),
    (
        _GOOD.replace('rho_A="25.0782"', 'rho_A="-25"'),
        r"link 'link2', <flexpin:beam> rho_A: must be a finite number > 0",
    ),
    (_GOOD.replace('EA="3.2e9"', 'EA="nan"'), r"<flexpin:beam> EA: must be a finite number > 0, got 'nan'"),
    (_GOOD.replace('EA="3.2e9"', 'EA="inf"'), r"<flexpin:beam> EA: must be a finite number > 0, got 'inf'"),
    (_GOOD.replace('EA="3.2e9"', 'EA="lots"'), r"<flexpin:beam> EA: expected a number, got 'lots'"),
    (_GOOD + ' EI_zz="1"', r"link 'link2', <flexpin:beam>: unknown attribute 'EI_zz'; did you mean 'EI_z'\?"),
    (_GOOD + ' dampingratio="0.1"', r"unknown attribute 'dampingratio'; did you mean 'damping_ratio'\?"),
    (_GOOD + ' n_bending="1.5"', r"<flexpin:beam> n_bending: must be an integer 0..6, got '1.5'"),
    (_GOOD + ' n_bending="two"', r"n_bending: must be an integer 0..6, got 'two'"),
    (_GOOD + ' n_bending="7"', r"n_bending: must be an integer 0..6, got '7'"),
    (_GOOD + ' n_bending="-1"', r"n_bending: must be an integer 0..6, got '-1'"),
    (_GOOD + ' stretch="yes"', r"<flexpin:beam> stretch: must be a boolean \(true, false, 1 or 0\), got 'yes'"),
    (_GOOD + ' torsion="2"', r"torsion: must be a boolean"),
    (_GOOD + ' damping_ratio="1.5"', r"damping_ratio: must be in \[0, 1\), got '1.5'"),
    (_GOOD + ' length="6.0"', r"<flexpin:beam> length: 6.0 m disagrees with the offset of joint 'elbow_pitch', 6.37 m"),
    (_GOOD + ' n_bending="0" stretch="0" torsion="false"', r"link 'link2', <flexpin:beam>: no elastic modes selected"),
]


@pytest.mark.parametrize("attrs, message", BAD, ids=[m[:40] for _, m in BAD])
def test_malformed_attribute_is_a_one_line_error(tmp_path, attrs, message):
    p = _write(tmp_path, _link2_tag(TAGGED.read_text(), _with_attrs(attrs)))
    with pytest.raises(InputError) as err:
        flexpin.FlexibleArm.from_urdf(p)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith("urdf: arm.urdf, link 'link2'")
    assert re.search(message, msg), msg


def test_optional_attributes_are_read(tmp_path):
    attrs = (
        _GOOD.replace('GJ="2.3e6"', "")
        + ' n_bending="3" stretch="false" torsion="0" damping_ratio="0.02" length="6.37"'
    )
    p = _write(
        tmp_path, _link2_tag(TAGGED.read_text(), _with_attrs(attrs.replace('rho_J="0.072" ', 'rho_J="7.20845e-2" ')))
    )
    b = read_beam_tags(p)["link2"]
    assert (b.n_bending, b.stretch, b.torsion, b.damping_ratio, b.length, b.EA) == (3, False, False, 0.02, 6.37, 3.2e9)
    assert flexpin.FlexibleArm.from_urdf(p).links[0].beam == b


def _move_tag(text: str, link: str) -> str:
    """Move link2's element into ``link``."""
    m = _ELEMENT.search(text)
    tag = m.group(0)
    text = text[: m.start()] + text[m.end() :]
    if link == "base_link":
        return text.replace('<link name="base_link"/>', f'<link name="base_link">{tag}\n  </link>')
    if link == "ee":
        return text.replace('<link name="ee"/>', f'<link name="ee">{tag}\n  </link>')
    i = text.index(f'<link name="{link}">')
    j = text.index("</link>", i)
    return text[:j] + tag.strip() + "\n  " + text[j:]


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda t: _move_tag(t, "base_link"),
            r"link 'base_link' \(flexpin:beam\): the fixed base link cannot be flexible",
        ),
        (lambda t: _move_tag(t, "ee"), r"link 'ee' \(flexpin:beam\): the link hangs on the fixed joint 'ee_fixed'"),
        (lambda t: _move_tag(t, "link5"), r"link 'link5' \(flexpin:beam\): the offset of joint 'wrist_roll' is zero"),
        (
            lambda t: _link2_tag(t, _ELEMENT.search(t).group(0) * 2),
            r"link 'link2': two <flexpin:beam> elements; a link carries at most one",
        ),
        (
            lambda t: _link2_tag(t, _ELEMENT.search(t).group(0).replace("flexpin:beam", "flexpin:bem")),
            r"link 'link2': unknown element <flexpin:bem> \(did you mean <flexpin:beam>\?\)",
        ),
        (
            lambda t: t.replace('<material name="boom">', f'<flexpin:beam {_GOOD}/><material name="boom">', 1),
            r"<flexpin:beam> must be a direct child of a <link>",
        ),
        (
            lambda t: t.replace(NAMESPACE, "https://example.org/other"),
            r"link 'link2': <beam> is in namespace 'https://example.org/other'; flexpin reads xmlns:flexpin=",
        ),
        (
            lambda t: t.replace(f' xmlns:flexpin="{NAMESPACE}"', ""),
            r"is not well-formed XML: unbound prefix.*; declare xmlns:flexpin=\"https://flexpin.dev/urdf\" on <robot>",
        ),
    ],
    ids=["base", "fixed-joint", "zero-length", "two-tags", "unknown-element", "outside-link", "namespace", "unbound"],
)
def test_misplaced_tag_is_a_one_line_error(tmp_path, edit, message):
    p = _write(tmp_path, edit(TAGGED.read_text()))
    with pytest.raises(InputError) as err:
        flexpin.FlexibleArm.from_urdf(p)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("urdf: arm.urdf"), msg
    assert re.search(message, msg), msg


def test_tag_on_a_link_with_no_outboard_joint_or_end_effector(tmp_path):
    p = _write(tmp_path, _move_tag(TAGGED.read_text(), "link6"))
    with pytest.raises(
        InputError, match=r"link 'link6' \(flexpin:beam\): the link has no outboard joint or end-effector"
    ):
        flexpin.FlexibleArm.from_urdf(p, ee_frame="link4")
    # with ee on link6 the same element is a beam of length |ee offset| = 1.397 m
    assert read_beam_tags(p)["link6"].length == pytest.approx(1.397, abs=1e-15)


# ---------------------------------------------------------------------------- URDF mass vs ρA·L
RHO_A, L3 = 38.16221, 7.06  # ρA·L = 269.4252026 kg on link3


def _link3_inertial(mass: str, com: str = "3.53", iyy: str | None = None) -> str:
    """The SRMS file with link3's inertial replaced (inertias of the beam above, 7 digits)."""
    m = RHO_A * L3
    iyy = iyy or f"{m * L3 * L3 / 12:.7g}"
    text = TAGGED.read_text()
    i = text.index('<link name="link3">')
    a, b = text.index("<inertial>", i), text.index("</inertial>", i) + len("</inertial>")
    new = (
        f'<inertial>\n      <origin xyz="{com} 0 0" rpy="0 0 0"/>\n      <mass value="{mass}"/>\n'
        f'      <inertia ixx="{0.0680825 * L3:.7g}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{iyy}"/>\n    </inertial>'
    )
    text = text[:a] + new + text[b:]
    return text.replace('rho_A="14.195"', f'rho_A="{RHO_A}"')


def _fine_body(arm, link):
    lk = arm._link(link)
    return arm.model.inertias[arm._fine_joint_of(lk)]


def test_mass_rounded_in_the_7th_digit_is_the_beam(tmp_path, rng):
    """269.4252 kg for ρA·L = 269.4252026 kg (refused at the old 1e-9 tolerance): the residual body
    is clamped to zero — mass, first moment and inertia — and the arm is the exact-mass one."""
    assert RHO_A * L3 == pytest.approx(269.4252026, abs=1e-9)
    arm = flexpin.FlexibleArm.from_urdf(_write(tmp_path, _link3_inertial("269.4252")))
    res = _fine_body(arm, "link3")
    assert res.mass == 0.0
    np.testing.assert_array_equal(res.lever, 0.0)
    np.testing.assert_array_equal(res.inertia, 0.0)
    exact = flexpin.FlexibleArm.from_urdf(_write(tmp_path, _link3_inertial(repr(RHO_A * L3)), "exact.urdf"))
    assert _fine_body(exact, "link3").mass == 0.0
    # the rounded file's rigid model differs from the exact one by its 7-digit rounding only
    for _ in range(3):
        q = rng.normal(size=arm.nq) * 0.3
        np.testing.assert_allclose(
            arm.mass_matrix(q), exact.mass_matrix(q), rtol=0, atol=1e-6 * np.abs(exact.mass_matrix(q)).max()
        )
        np.testing.assert_array_equal(np.linalg.eigvalsh(arm.mass_matrix(q)) > 0, True)


@pytest.mark.parametrize("rel, ok", [(-0.9, True), (-1.1, False), (0.9, True), (1.1, True)])
def test_mass_threshold_both_sides(tmp_path, rel, ok):
    """URDF mass ρA·L (1 + rel·RESIDUAL_MASS_RTOL): within, the residual is clamped to zero; below,
    refused; above, a (tiny) residual body with a consistent inertia is kept."""
    m = RHO_A * L3 * (1.0 + rel * RESIDUAL_MASS_RTOL)
    p = _write(tmp_path, _link3_inertial(repr(m)))
    if ok:
        res = _fine_body(flexpin.FlexibleArm.from_urdf(p), "link3")
        if abs(rel) < 1:
            assert res.mass == 0.0
        else:
            assert res.mass == pytest.approx(m - RHO_A * L3, rel=1e-6)
            S = 0.5 * np.trace(res.inertia) * np.eye(3) - res.inertia
            assert np.linalg.eigvalsh(S).min() >= -1e-15 * np.abs(res.inertia).max()
    else:
        with pytest.raises(
            InputError, match=r"^flexible\['link3'\]\.rho_A: the beam mass rho_A\*L = 269\.425203 kg exceeds"
        ):
            flexpin.FlexibleArm.from_urdf(p)


def test_heavier_link_keeps_a_physical_residual(tmp_path):
    """A link of beam + 5 kg point mass at the tip: the residual is that point mass, exactly."""
    mb, mp = RHO_A * L3, 5.0
    m = mb + mp
    com = (mb * L3 / 2 + mp * L3) / m
    # transverse inertia about the link COM: beam m L²/12 + m_b (L/2 − c)² + m_p (L − c)²
    iyy = mb * L3 * L3 / 12 + mb * (L3 / 2 - com) ** 2 + mp * (L3 - com) ** 2
    p = _write(tmp_path, _link3_inertial(repr(m), repr(com), repr(iyy)))
    res = _fine_body(flexpin.FlexibleArm.from_urdf(p), "link3")
    assert res.mass == pytest.approx(mp, rel=1e-12)
    np.testing.assert_allclose(res.lever, [L3, 0, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.inertia, 0.0, atol=1e-7)


@pytest.mark.parametrize(
    "kw, message",
    [
        (
            dict(mass="269.4252", com="3.0"),
            r"flexible\['link3'\]: the URDF mass of the link is the beam's.*centre of mass",
        ),
        (
            dict(mass="269.4252", iyy="2000"),
            r"flexible\['link3'\]: the URDF mass of the link is the beam's.*rotational inertia",
        ),
        (
            dict(mass="279.4252", iyy="1000"),
            r"flexible\['link3'\]: the URDF inertia of the link minus the beam's leaves a residual body",
        ),
    ],
    ids=["com", "inertia", "not-positive"],
)
def test_inconsistent_residual_is_refused(tmp_path, kw, message):
    """Equal masses but another COM or inertia; or 10 kg more and less transverse inertia than the beam
    alone (a residual no mass distribution has)."""
    p = _write(tmp_path, _link3_inertial(**kw))
    with pytest.raises(InputError, match=message) as err:
        flexpin.FlexibleArm.from_urdf(p)
    assert "\n" not in str(err.value)


def test_unknown_ee_frame_is_named_before_the_tags_use_it(tmp_path):
    p = _write(tmp_path, _move_tag(TAGGED.read_text(), "link6"))
    with pytest.raises(InputError, match=r"^ee_frame"):
        flexpin.FlexibleArm.from_urdf(p, ee_frame="tool0")
