"""Every task module registers its tasks on import.

  slide                slide_cube_to_target                                   (thesis eqs 3.1-3.5)
  remove_from_zone     remove_from_zone                                       (eqs 3.6-3.13)
  extraction           grasp_extraction, extraction_grasp_areas_{1pair,2pairs} (eqs 3.14-3.20)
  distractors          extraction_distractors_{a,b,random}                    (eqs 3.21-3.23)
  random_cube          reach_random_cube, grasp_random_cube                   (eqs 3.14-3.17)
  isolation            object_isolation                                       (thesis §1.1's goal)
  vision               vision_extraction_{any,grasp}                          (§3.3, camera images)
                       vision_object_isolation                                (object_isolation from images)
  point_reach          point_reach                                            (a pure-JAX point mass, for tests)
"""

from mjx_envs.tasks import distractors  # noqa: F401
from mjx_envs.tasks import extraction  # noqa: F401
from mjx_envs.tasks import isolation  # noqa: F401
from mjx_envs.tasks import point_reach  # noqa: F401
from mjx_envs.tasks import random_cube  # noqa: F401
from mjx_envs.tasks import remove_from_zone  # noqa: F401
from mjx_envs.tasks import slide  # noqa: F401
from mjx_envs.tasks import vision  # noqa: F401
