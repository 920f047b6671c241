"""Small hand-written URDF robots for the import and entry-point tests (written to tmp_path by the tests)."""

LIMIT = '<limit lower="-2" upper="2" effort="1" velocity="1"/>'
AXES = ["0 0 1", "0 1 0", "0 0 1", "0 1 0", "0 0 1", "0 1 0", "0 0 1", "1 0 0", "0 0 1"]


def mimic_arm_urdf() -> str:
    """A 9-joint serial arm j1..j9 (links l0..l9, frame 'tool' on l9) where j2 mimics j1 (on the chain from the
    root), 'probe_joint' on a branch off l5 mimics j9 (off the chain, its leader on it), and 'finger_b' mimics
    'finger_a', both on l9 (a gripper, off every chain below)."""
    links = "".join(f'<link name="l{k}"/>' for k in range(10))
    joints = []
    for k in range(1, 10):
        mimic = '<mimic joint="j1" multiplier="-1.5" offset="0.2"/>' if k == 2 else ""
        joints.append(f'<joint name="j{k}" type="revolute"><parent link="l{k - 1}"/><child link="l{k}"/>'
                      f'<origin xyz="0.03 0.01 0.12" rpy="0.1 0 0"/><axis xyz="{AXES[k - 1]}"/>{LIMIT}{mimic}</joint>')
    extra = f"""
  <link name="tool"/><link name="probe"/><link name="finger_a_link"/><link name="finger_b_link"/>
  <joint name="tool_joint" type="fixed"><parent link="l9"/><child link="tool"/><origin xyz="0 0 0.1"/></joint>
  <joint name="probe_joint" type="revolute"><parent link="l5"/><child link="probe"/><origin xyz="0.1 0 0"/>
    <axis xyz="0 1 0"/>{LIMIT}<mimic joint="j9" multiplier="1" offset="0"/></joint>
  <joint name="finger_a" type="revolute"><parent link="l9"/><child link="finger_a_link"/><origin xyz="0 0.02 0.05"/>
    <axis xyz="1 0 0"/>{LIMIT}</joint>
  <joint name="finger_b" type="revolute"><parent link="l9"/><child link="finger_b_link"/><origin xyz="0 -0.02 0.05"/>
    <axis xyz="1 0 0"/>{LIMIT}<mimic joint="finger_a" multiplier="-1" offset="0"/></joint>
"""
    return f'<?xml version="1.0"?>\n<robot name="mimic_arm">\n  {links}\n  ' + "\n  ".join(joints) + extra + "</robot>\n"



ON_CHAIN = dict(tip="tool", base=None)  # j1..j9: j2 is a mimic joint
LEADER_ON_CHAIN = dict(tip="tool", base="l2")  # j3..j9: probe_joint mimics j9
FINE = dict(tip="l8", base="l2")  # j3..j8: fingers and probe are off the chain, their leaders too


def serial_urdf(n, limits=None, joint_type="revolute"):
    """n joints j1..jn in series, links l0..ln, tool frame 'tool'; limits[k] = (lower, upper) of joint k+1."""
    links = "".join(f'<link name="l{k}"/>' for k in range(n + 1)) + '<link name="tool"/>'
    joints = []
    for k in range(1, n + 1):
        lo, hi = (limits or {}).get(k - 1, (-2.0, 2.0))
        kind = joint_type if k == 3 else "revolute"
        joints.append(f'<joint name="j{k}" type="{kind}"><parent link="l{k - 1}"/><child link="l{k}"/>'
                      f'<origin xyz="0.02 0 0.1" rpy="{0.3 * k} 0 0"/><axis xyz="0 {k % 2} {1 - k % 2}"/>'
                      f'<limit lower="{lo}" upper="{hi}" effort="1" velocity="1"/></joint>')
    joints.append(f'<joint name="tool_joint" type="fixed"><parent link="l{n}"/><child link="tool"/>'
                  '<origin xyz="0 0 0.1"/></joint>')
    return f'<robot name="serial{n}">{links}{"".join(joints)}</robot>'
