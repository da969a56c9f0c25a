"""The URDF texts that tests/body (the importer) and tests/server (character uploads) share.

A plain module, not fixtures, because test_importer parametrizes over HOSTILE's keys and builds its
own variants from QUADRUPED and XXE at collection time, which a fixture cannot serve. Server tests get
these through the `quadruped_urdf`, `quadruped_sidecar` and `hostile_urdfs` fixtures of tests/conftest.py.
"""

from service.body import character as C

LEG = """
  <link name="{side}_thigh">
    <inertial><origin xyz="0 0 -0.04"/><mass value="0.3"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -0.04"/><geometry><capsule radius="0.02" length="0.04"/></geometry></collision>
  </link>
  <link name="{side}_shin">
    <inertial><origin xyz="0 0 -0.04"/><mass value="0.2"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="meshes/shin.stl"/></geometry></visual>
    <collision><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.018" length="0.08"/></geometry></collision>
  </link>
  <joint name="{side}_hip" type="revolute">
    <parent link="base"/><child link="{side}_thigh"/><origin xyz="{x} {y} -0.03"/><axis xyz="0 1 0"/>
    <limit lower="-0.6" upper="0.6" effort="10" velocity="10"/>
  </joint>
  <joint name="{side}_knee" type="revolute">
    <parent link="{side}_thigh"/><child link="{side}_shin"/><origin xyz="0 0 -0.08"/><axis xyz="0 1 0"/>
    <limit lower="-0.6" upper="0.6" effort="6" velocity="10"/>
  </joint>"""

QUADRUPED = """<?xml version="1.0"?>
<robot name="quad">
  <link name="base">
    <inertial><mass value="1.5"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><box size="0.36 0.24 0.06"/></geometry></collision>
  </link>{legs}
</robot>
""".replace("{legs}", "".join(
    LEG.format(side=s, x=x, y=y) for s, x, y in (("fl", 0.14, 0.1), ("fr", 0.14, -0.1), ("hl", -0.14, 0.1), ("hr", -0.14, -0.1))
))

SIDECAR = {
    "description": "a test quadruped",
    "forbidden_ground_links": ["base"],
    "mirror": {"fl_hip": "fr_hip", "fl_knee": "fr_knee", "hl_hip": "hr_hip", "hl_knee": "hr_knee"},
    "joints": {name: {"babble": {"angle": [-0.3, 0.3], "velocity": [-1, 1]}}
               for name in ("fl_hip", "fr_hip", "hl_hip", "hr_hip", "fl_knee", "fr_knee", "hl_knee", "hr_knee")},
}


def urdf(old, new):
    assert old in QUADRUPED
    return QUADRUPED.replace(old, new, 1)


def many_links(n):
    links = "".join(f'<link name="l{i}"><inertial><mass value="1"/></inertial><collision><geometry>'
                    f'<sphere radius="0.01"/></geometry></collision></link>' for i in range(n))
    joints = "".join(f'<joint name="j{i}" type="continuous"><parent link="l{i}"/><child link="l{i + 1}"/></joint>'
                     for i in range(n - 1))
    return f'<robot name="long">{links}{joints}</robot>'


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">]>
<robot name="&lol3;"/>"""

XXE = """<?xml version="1.0"?>
<!DOCTYPE robot [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>
<robot name="&xxe;"><link name="base"/></robot>"""

SHIN_MASS = '<mass value="0.2"/>'
KNEE_LIMIT = '<limit lower="-0.6" upper="0.6" effort="6"'
SHIN_MESH = 'filename="meshes/shin.stl"'
EXTRA_LINK = '<link name="tail"><inertial><mass value="0.1"/></inertial><collision><geometry><sphere radius="0.01"/></geometry></collision></link>'

HOSTILE = {
    "xxe": (XXE, r"<!ENTITY> external entity 'xxe' \(SYSTEM 'file:///etc/passwd'\) is forbidden"),
    "billion laughs": (BILLION_LAUGHS, r"<!ENTITY> entity 'lol' is forbidden.*no entity expansion"),
    "dtd": ('<?xml version="1.0"?><!DOCTYPE robot SYSTEM "robot.dtd"><robot name="r"/>', r"<!DOCTYPE robot> is forbidden"),
    "absolute mesh": (urdf(SHIN_MESH, 'filename="/etc/passwd"'), r"link 'fl_shin' <mesh> filename='/etc/passwd': absolute paths"),
    "dotdot mesh": (urdf(SHIN_MESH, 'filename="meshes/../../secret.stl"'), r"link 'fl_shin' <mesh> filename=.*'\.\.' is not allowed"),
    "file url": (urdf(SHIN_MESH, 'filename="file:///etc/passwd"'), r"link 'fl_shin' <mesh> filename='file:///etc/passwd': URLs"),
    "package url": (urdf(SHIN_MESH, 'filename="package://quad/shin.stl"'), r"link 'fl_shin' <mesh> .*URLs"),
    "windows path": (urdf(SHIN_MESH, 'filename="C:\\\\Windows\\\\win.ini"'), r"link 'fl_shin' <mesh> .*drive letters"),
    "collision mesh": (urdf('<capsule radius="0.02" length="0.04"/>', '<mesh filename="thigh.stl"/>'),
                       r"link 'fl_thigh' <collision>: mesh geometry \('thigh.stl'\) is not supported"),
    "too many links": (many_links(C.MAX_LINKS + 1), r"129 links and 128 joints; at most 128"),
    "negative mass": (urdf(SHIN_MASS, '<mass value="-1"/>'), r"link 'fl_shin': mass value must be positive"),
    "zero mass": (urdf(SHIN_MASS, '<mass value="0"/>'), r"link 'fl_shin': mass value must be positive"),
    "nan mass": (urdf(SHIN_MASS, '<mass value="nan"/>'), r"link 'fl_shin': mass value is not finite"),
    "inf mass": (urdf(SHIN_MASS, '<mass value="1e999"/>'), r"link 'fl_shin': mass value is not finite"),
    "text mass": (urdf(SHIN_MASS, '<mass value="heavy"/>'), r"link 'fl_shin': mass value is not a number"),
    "no mass": (urdf(SHIN_MASS, ''), r"link 'fl_shin': no <inertial><mass>"),
    "nan limit": (urdf(KNEE_LIMIT, '<limit lower="nan" upper="0.6" effort="6"'), r"joint 'fl_knee': limit lower is not finite"),
    "inf limit": (urdf(KNEE_LIMIT, '<limit lower="-0.6" upper="inf" effort="6"'), r"joint 'fl_knee': limit upper is not finite"),
    "lower above upper": (urdf(KNEE_LIMIT, '<limit lower="0.6" upper="-0.6" effort="6"'),
                          r"joint 'fl_knee': limit lower 0.6 is above upper -0.6"),
    "zero effort": (urdf(KNEE_LIMIT, '<limit lower="-0.6" upper="0.6" effort="0"'), r"joint 'fl_knee': limit effort must be positive"),
    "unknown joint type": (urdf('name="fl_knee" type="revolute"', 'name="fl_knee" type="prismatic"'),
                           r"joint 'fl_knee': joint type 'prismatic' is not supported"),
    "fixed joint": (urdf('name="fl_knee" type="revolute"', 'name="fl_knee" type="fixed"'),
                    r"joint 'fl_knee': fixed joints are not supported; merge link 'fl_shin' into 'fl_thigh'"),
    "rotated joint": (urdf('<origin xyz="0 0 -0.08"/>', '<origin xyz="0 0 -0.08" rpy="0 0.3 0"/>'),
                      r"joint 'fl_knee': origin rpy '0 0.3 0' rotates the child frame"),
    "cycle": (urdf("</robot>", '<joint name="loop" type="continuous"><parent link="fl_shin"/><child link="base"/></joint></robot>'),
              r"the joints form a cycle: every link has a parent joint"),
    "cycle beside the tree": (urdf("</robot>", EXTRA_LINK + EXTRA_LINK.replace("tail", "tip")
                                   + '<joint name="a" type="continuous"><parent link="tail"/><child link="tip"/></joint>'
                                   + '<joint name="b" type="continuous"><parent link="tip"/><child link="tail"/></joint></robot>'),
                              r"the joints form a cycle through links 'tail', 'tip'"),
    "disconnected link": (urdf("</robot>", EXTRA_LINK + "</robot>"), r"links 'base', 'tail' have no parent joint"),
    "two parents": (urdf('<child link="fl_shin"/>', '<child link="fr_shin"/>'),
                    r"link 'fr_shin' has two parent joints: 'fl_knee' and 'fr_knee'"),
    "unknown link": (urdf('<child link="fl_shin"/>', '<child link="fl_foot"/>'), r"joint 'fl_knee': child link 'fl_foot' is not defined"),
    "duplicate link": (urdf("</robot>", EXTRA_LINK.replace("tail", "fl_shin") + "</robot>"), r"link 'fl_shin' is defined twice"),
    "duplicate joint": (urdf('name="fl_knee" type', 'name="fl_hip" type'), r"joint 'fl_hip' is defined twice"),
    "missing joint type": (urdf('name="fl_knee" type="revolute"', 'name="fl_knee"'), r"joint 'fl_knee': missing required attribute 'type'"),
    "missing link name": (urdf('<link name="fl_shin">', "<link>"), r"link #3: missing required attribute 'name'"),
    "missing parent link": (urdf('<parent link="fl_thigh"/>', "<parent/>"), r"joint 'fl_knee' <parent>: missing required attribute 'link'"),
    "missing limit": (urdf(KNEE_LIMIT + ' velocity="10"/>', ""), r"joint 'fl_knee': revolute joint without <limit>"),
    "bad name": (urdf('"fl_shin"', '"fl shin"').replace('link="fl_shin"', 'link="fl shin"'), r"link 'fl shin': names must be"),
    "xacro": (urdf('<robot name="quad">', '<robot name="quad" xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:property name="a" value="1"/>'),
              r"xacro}property 'a': namespaced elements \(xacro\?"),
    "huge box": (urdf('<box size="0.36 0.24 0.06"/>', '<box size="1e9 0.24 0.06"/>'),
                 r"link 'base' <collision>: box sizes must lie between 0.0001 and 100 m"),
    "tiny sphere": (urdf('<capsule radius="0.02" length="0.04"/>', '<sphere radius="1e-300"/>'),
                    r"link 'fl_thigh' <collision>: sphere sizes must lie between"),
    "huge mass": (urdf(SHIN_MASS, '<mass value="1e30"/>'), r"link 'fl_shin' <collision>: mass 1e\+30 kg must lie between"),
    "huge effort": (urdf(KNEE_LIMIT, '<limit lower="-0.6" upper="0.6" effort="1e300"'), r"joint 'fl_knee': torque limit 1e\+300 N m is above"),
    "far joint": (urdf('<origin xyz="0 0 -0.08"/>', '<origin xyz="0 0 -1e8"/>'), r"joint 'fl_knee': origin lies more than 100 m"),
    "rotated box": (urdf('<collision><geometry><box', '<collision><origin rpy="0 0 0.5"/><geometry><box'),
                    r"link 'base' <collision>: box is rotated off the link's axes"),
    "deep nesting": ("<robot>" + "<a>" * 100_000 + "</a>" * 100_000 + "</robot>", r"no movable joint"),
    "wrong root": ("<html><body/></html>", r"root element <html>: expected <robot> \(URDF\) or <mujoco> \(MJCF\)"),
    "garbage": (b"\x89PNG\r\n\x1a\n\x00\x00 not xml at all", r"not well-formed XML"),
    "truncated": (QUADRUPED[: len(QUADRUPED) // 2], r"not well-formed XML"),
    "empty": ("", r"file is empty"),
    "huge": (b"<robot>" + b" " * C.MAX_FILE_BYTES + b"</robot>", r"larger than 2000000 bytes"),
}
