"""NETM's expert pipeline (the paper's section 3.1.1): demonstrations, GAIL, the experience filter, M_e.

- ``demos``: the scripted expert's successful episodes, as an ``.npz`` file and as padded data
- ``discriminator``: D(s, a), its loss and the generator's reward
- ``config``: :class:`GailConfig`, every setting of the pipeline
- ``generator``: the generator's agent, its behaviour-cloned warm start, one episode of play
- ``pipeline``: one GAIL round (generator, filter into M_e, discriminator) as pure functions
- ``rounds``: rounds on a training state: the jitted round program and the pre-fill of M_e
"""
