"""`dyad simulate`: placeholder until the simulator lands (issue: simulated dyad)."""
import hydra
from omegaconf import DictConfig


@hydra.main(version_base="1.3", config_path="pkg://dyad.conf", config_name="simulate")
def main(cfg: DictConfig) -> None:
    print(cfg)
