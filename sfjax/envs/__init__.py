from sfjax.envs import reacher
