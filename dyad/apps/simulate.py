"""`dyad simulate`: write a simulated dyad corpus (Hydra app; config ``conf/simulate.yaml``).

Examples::

    dyad simulate out=data/sim                          # 5 sessions x 2 dialogs x 6 min (1 h)
    dyad simulate out=data/sim_iemocap layout=iemocap   # the IEMOCAP tree
    dyad simulate out=data/paper dialogs_per_session=24 minutes=5   # ~10 h, paper scale
    dyad simulate out=data/sim seed=3 engagement.good_laugh_gain=0.5 overwrite=true
"""

from __future__ import annotations

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from dyad.simulate.config import SimulateAppConfig

ConfigStore.instance().store(name="simulate_schema", node=SimulateAppConfig)


@hydra.main(version_base="1.3", config_path="pkg://dyad.conf", config_name="simulate")
def main(cfg: DictConfig) -> None:
    """Generate the corpus that ``cfg`` describes and print where it went."""
    from dyad.simulate.config import sim_config_from
    from dyad.simulate.writer import simulate_corpus

    opts = OmegaConf.to_container(cfg, resolve=True)
    sim = sim_config_from(opts)
    out = simulate_corpus(sim, cfg.out, layout=cfg.layout, progress=cfg.progress, overwrite=cfg.overwrite)
    hours = sim.sessions * sim.dialogs_per_session * sim.minutes / 60.0
    print(f"wrote {sim.sessions * sim.dialogs_per_session} simulated dialogs ({hours:.2f} h, layout={cfg.layout}, "
          f"seed={sim.seed}) to {out}")
