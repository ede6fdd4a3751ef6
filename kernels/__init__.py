"""Warp kernels of buddy-warp: pure functions of arrays, batched over worlds.

- `kernels.interaction_graph`: full and embedded interaction-graph edge features, from positions or
  straight from Newton's `state.body_q`.
- `kernels.rewards`: the interaction-imitation reward (the one source of its formula), its fused path
  from `body_q` for the training loop, and the root-height, tilt and torque regularisers.
- `kernels.array_interop`: torch tensors or Warp arrays in, the same kind out, zero-copy.

Nothing here imports the rest of the project. Device follows the inputs; CPU by default.
"""
