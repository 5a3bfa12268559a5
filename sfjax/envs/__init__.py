"""The envs as values (``base.Env``): the Reacher (``reacher``), its two-hinge arm in closed form read from a MuJoCo model (``arm``). Imports nothing else of sfjax."""
