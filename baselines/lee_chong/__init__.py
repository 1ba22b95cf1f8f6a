"""The rule controller of Lee & Chong (2008) as a policy acting from the observation alone.

Every robot runs the same memoryless rule on its own observation (``swarm_env.params.
ObservationLayout``): goal direction G, the K nearest robots within SB as relative positions
with a mask, and L lidar ranges, all in the robot's own frame with the robot at the origin.
Nothing else is read: no world state, no robot identities, no memory between steps. So the
controller is as decentralised as the paper's robots, and it is compared with learned
policies on equal terms.

The paper's flowchart (Fig. 2) picks one of three behaviours per robot and cycle:

- **partition** (§4.2, ``partition.find_passageways``) when an obstacle is seen within SB
  in the forward field: passageways between obstacle hits (or an obstacle and the SB edge)
  are found in the lidar ring, the favourite one maximises |f_j| = w_j/d_j (eq. 8), and
  its area A(|f|max) replaces A(G) in the sector rule;
- **unification** (§4.3, ``unification.unification_rule``) when no obstacle is seen but
  robots of another swarm are (``unification.other_swarm_slots``): the unification area
  A(U) and the end points p_rn, p_ln of r_i's own lattice arc;
- **maintenance** (§4.1, ``maintenance.sector_rule``) otherwise: s1 = the nearest robot in
  A(G), else the virtual point p_v at d_v along G; s2 minimises |p_s1 − p_s2| + |p_s2 − p_i|.

Each computes the target p_ti with ALGORITHM-1 (``algorithm1.phi_interaction``). Read
literally the rules do not move the swarm toward the goal (the front robots' triangles with
p_v settle within a few hundredths of d_u), so by default every robot also advances by
``drift``·max_step along its area direction, G or f_max: the paper's "maintenance while
navigating toward a goal" (§2) and "|f|max forces r_i to move in a certain direction"
(§4.2). The action is the displacement to the target as a fraction of ``max_step``, capped
at norm 1. A fourth code, **isolated**, marks robots that see no robot at all.

Points the paper leaves open are parameters of ``LeeChongPolicy`` (``choices.
ControllerChoices``); ``docs/controller.md`` gives the reason for each default and what was
measured. Whole readings of the paper, each a ``ControllerChoices``, are named in
``readings.READINGS`` (``LeeChongPolicy(env, reading="hybrid")``).

The rule kernels work on complex points x + iy in the frame of each robot's area direction
(``geometry.NeighborFrame``), vectorised over a leading robot axis; the only loop is the
growth of the K-node link graph in ``unification.other_swarm_slots``, which stops as soon as
it stops changing.

Modules: ``geometry`` (complex points, the neighbour frame, tie-breaking), ``algorithm1``,
``maintenance`` (the sector rule, shared with partition), ``partition`` (passageways),
``unification`` (other-swarm detection and the unification rule), ``choices``,
``readings`` and ``policy``.
"""

from baselines.lee_chong.choices import (
    ISOLATED_MODES,
    NAVIGATION_READINGS,
    PARTITION_TRIGGERS,
    PASSAGEWAY_BOUNDS,
    UNIFICATION_GATES,
    ControllerChoices,
)
from baselines.lee_chong.maintenance import NO_ROBOT, VIRTUAL
from baselines.lee_chong.policy import (
    BEHAVIORS,
    ISOLATED,
    MAINTENANCE,
    PARTITION,
    UNIFICATION,
    LeeChongPolicy,
)
from baselines.lee_chong.readings import DEFAULT_READING, READINGS
from baselines.lee_chong.unification import detects_other_swarm

__all__ = [
    "BEHAVIORS",
    "DEFAULT_READING",
    "ISOLATED",
    "ISOLATED_MODES",
    "MAINTENANCE",
    "NAVIGATION_READINGS",
    "NO_ROBOT",
    "PARTITION",
    "PARTITION_TRIGGERS",
    "PASSAGEWAY_BOUNDS",
    "READINGS",
    "UNIFICATION",
    "UNIFICATION_GATES",
    "VIRTUAL",
    "ControllerChoices",
    "LeeChongPolicy",
    "detects_other_swarm",
]
