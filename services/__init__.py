"""The LatticeTwin services, one folder each; they share data through proto/, never code."""
