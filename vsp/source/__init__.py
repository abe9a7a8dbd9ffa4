"""Frame sources: where the images come from (the first stage of the pipeline)."""

from vsp.source.synthetic import SyntheticCamera, tag_bits

__all__ = ["SyntheticCamera", "tag_bits"]
