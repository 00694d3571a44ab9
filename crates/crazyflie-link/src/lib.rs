//! Layer: async link + client over a transport trait. Pure: no web dependencies.
