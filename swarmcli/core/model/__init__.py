"""The model's numbers: physical and numerical parameters (paper Table 1, eqs. 3-5), the
quantities derived from them and the physics options, validated once (``params.Params``).

Imports nothing of swarm but ``swarmcli.errors``: every other room may read a Params.
"""
