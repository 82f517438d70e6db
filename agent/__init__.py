"""elden_kitchen.agent: ELDEN (exploration via local dependencies) for any factored Gymnasium env.

This layer never imports `elden_kitchen`: it reads a factor spec through the protocol in `spec.py`
and takes env ids or factories and datasets as arrays.
"""
