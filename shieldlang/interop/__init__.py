"""Storm and PRISM interoperability (docs/storm.md): export a shield's world and property
(DRN, PRISM, the properties file) and cross-check its tables with Storm (`stormpy`, optional)."""
