"""Campaigns: many simulated runs or log replays on the Dask engine (docs/campaigns.md)."""
