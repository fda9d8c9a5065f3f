"""The ``watch`` section of a workflow: where new passes arrive and which ones count."""

from __future__ import annotations

from pydantic import AwareDatetime, Field, model_validator

from geofire.config import Float, InputPath, Int, Section

__all__ = ["WatchConfig", "StacApiConfig"]


class StacApiConfig(Section):
    """A STAC API to search (needs network and pystac-client)."""

    url: str = Field(description="STAC API root, e.g. https://earth-search.aws.element84.com/v1")
    collections: list[str] = Field(default_factory=lambda: ["sentinel-2-l2a"],
                                   description="Collections to search")
    max_items: Int = Field(50, ge=1, le=10000, description="At most this many items per search")


class WatchConfig(Section):
    """Sources of new satellite passes for ``geofire watch`` and the filters applied to them.

    Every source is filtered by AOI intersection (scene footprint vs the workflow's AOI),
    sensing-time range and cloud cover; scenes without a footprint or cloud cover pass the
    corresponding filter (the satellite step still checks overlap).
    """

    inbox: list[InputPath] = Field(default_factory=list,
                                   description="Folders where products arrive (.SAFE, .zip, per-band COG folders)")
    stac_catalog: list[InputPath] = Field(default_factory=list,
                                          description="Local static STAC catalogs (catalog.json / collection.json)")
    stac_api: StacApiConfig | None = Field(None, description="A STAC API search (network)")
    start: AwareDatetime | None = Field(None, description="Only scenes sensed at or after this time (UTC)")
    end: AwareDatetime | None = Field(None, description="Only scenes sensed before this time (UTC)")
    max_cloud_cover: Float | None = Field(None, ge=0, le=100,
                                          description="Skip scenes with more cloud cover (percent)")
    min_overlap: Float = Field(0.0, ge=0, le=1,
                               description="Fraction of the AOI the footprint must cover (0: any intersection)")
    settle_s: Float = Field(30.0, ge=0, description="A file must be unchanged this long before it is used (s)")
    max_attempts: Int = Field(4, ge=1, description="Give up on a scene after this many failed runs")
    retry_backoff_s: Float = Field(60.0, ge=0,
                                   description="Wait before the first retry; doubles after each failure (s)")
    retry_backoff_max_s: Float = Field(6 * 3600.0, ge=0, description="Longest wait between retries (s)")

    @model_validator(mode="after")
    def _check_range(self) -> WatchConfig:
        if self.start and self.end and self.end <= self.start:
            raise ValueError(f"end {self.end.isoformat()} is not after start {self.start.isoformat()}")
        return self

    def has_sources(self) -> bool:
        return bool(self.inbox or self.stac_catalog or self.stac_api)
