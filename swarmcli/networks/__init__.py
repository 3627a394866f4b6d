"""The shipped networks (``tree5``, ``straight``, ``y``) as network files (schemas/network-v1.md):
data only, read by ``core.network.vessels.load_network``; this package imports nothing."""
