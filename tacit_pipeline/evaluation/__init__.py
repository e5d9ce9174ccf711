"""Layer 3: closed-loop rollouts and the §IV-D diagnostics, tables and figures. Imports
``common`` (and, in its docs only, the simulator's interface)."""
