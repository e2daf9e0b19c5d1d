"""Design studies: differentiable ensemble objectives and the nozzle area-ratio study."""
