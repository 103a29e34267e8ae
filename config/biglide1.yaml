# biglide1: the paper's machine (Wenger, Gosselin, Chablat), dimensioned by the
# section 3.2 synthesis for a 1 m^2 work area (pkm-design). Loaded after
# config/common.yaml, which holds what the three machines share; a parameter
# given here overrides it (in the same node's section for node-specific ones).
/**:
  ros__parameters:
    architecture: biglide1
