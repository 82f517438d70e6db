"""Gymnasium environments: the kitchen (Kitchen-v0, KitchenLowLevel-v0) and the seed's grid worlds."""
