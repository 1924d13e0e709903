#!/usr/bin/env python3
"""Independent check of rt-core's kinematics with `ikpy` (PyPI), which reads the same URDF itself.

Called by rt-core/tests/kinematics_ikpy.rs with a JSON file: the URDF path and, per arm, the ikpy
base elements (root link, joints and links down to the arm's base link), forward-kinematics cases
(joint angles and the 4x4 tool pose rt-core computed) and inverse-kinematics cases (a target pose
and the joint angles rt-core's IK returned). ikpy's forward kinematics must give the same tool
pose (1e-9 m and rad) for the FK cases, and put the tool on the target for the IK solutions
(1e-4 m, 1e-3 rad). Prints one summary line; exit 0 when everything agrees.
"""

import json
import sys
import warnings

import numpy as np

warnings.filterwarnings("ignore")  # ikpy warns that fixed links sit in its active-links mask
import ikpy.chain  # noqa: E402


def rotation_angle(a, b):
    """Angle between two rotations, rad; from the chord (accurate for small angles, unlike
    arccos of the trace, whose floor is 1e-8)."""
    chord = np.linalg.norm(a[:3, :3] - b[:3, :3]) / (2.0 * np.sqrt(2.0))
    return float(2.0 * np.arcsin(min(1.0, chord)))


def main() -> int:
    spec = json.load(open(sys.argv[1]))
    failures, fk_cases, ik_cases = [], 0, 0
    for arm in spec["arms"]:
        chain = ikpy.chain.Chain.from_urdf_file(spec["urdf"], base_elements=arm["base_elements"])
        moving = [i for i, l in enumerate(chain.links) if l.joint_type == "revolute"]
        if len(moving) != arm["joints"]:
            failures.append(f"{arm['name']}: ikpy finds {len(moving)} revolute joints, rt-core {arm['joints']}")
            continue

        def fk(q):
            full = np.zeros(len(chain.links))
            full[moving] = q
            return chain.forward_kinematics(full)

        for case in arm["fk"]:
            fk_cases += 1
            theirs, ours = fk(case["q"]), np.array(case["pose"])
            dp = np.linalg.norm(theirs[:3, 3] - ours[:3, 3])
            dr = rotation_angle(theirs, ours)
            if dp > 1e-9 or dr > 1e-9:
                failures.append(f"{arm['name']} FK {case['q']}: {dp:.2e} m, {dr:.2e} rad apart")
        for case in arm["ik"]:
            ik_cases += 1
            reached, target = fk(case["q"]), np.array(case["target"])
            dp = np.linalg.norm(reached[:3, 3] - target[:3, 3])
            dr = rotation_angle(reached, target)
            if dp > 1e-4 or dr > 1e-3:
                failures.append(f"{arm['name']} IK: solution misses the target by {dp:.2e} m, {dr:.2e} rad")
    for f in failures[:20]:
        print("FAIL", f)
    print(f"ikpy cross-check: {fk_cases} FK and {ik_cases} IK cases, {len(failures)} disagreements")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
