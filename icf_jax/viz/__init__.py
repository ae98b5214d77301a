"""Browser visualisation with viser."""
