//! Engine-facing helpers for the web app (lights found in a map, engine exports, AO lightmaps).
