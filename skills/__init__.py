"""elden_kitchen.skills: generic mink-IK manipulation skills for any arm model.

This layer never imports `elden_kitchen`: it takes a MuJoCo model, joint/site/geom names and targets.
"""
