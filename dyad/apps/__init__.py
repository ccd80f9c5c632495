"""Hydra applications behind the `dyad` console command."""
