"""Deep reinforcement learning on the single-UAV MDP, with JAX (the optional extra ``deep``).

`uavqirl.agents.deep.env` is the scenario's MDP as a gymnax environment (`UAVEnv`, built by
`uavqirl.agents.deep.env.make_env`): the transitions of `uavqirl.model.uav.mdp.step_rule`
written in ``jax.numpy``, so that thousands of copies run vmapped and jitted; its observations
are flat float vectors for a neural network. `uavqirl.agents.deep.requirements` checks that the
extra is installed (`uavqirl.agents.deep.requirements.require_deep`) and points JAX at a
persistent compilation cache (`uavqirl.agents.deep.requirements.configure_jax`).

This package imports without the extra: it names nothing that needs JAX. The modules that do
are imported on demand; the public face is `uavqirl.deep`, which checks the extra on import
and fails in one line where it is missing.
"""
