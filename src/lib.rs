//! lhgeo web app. Placeholder until the skeleton lands.
