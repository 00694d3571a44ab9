//! Layer: file formats over lhgeo-geometry types. Pure: no web dependencies.
