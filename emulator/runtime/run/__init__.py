"""One run's definition: its options (and the flags made from them), its layout and
its directory."""
