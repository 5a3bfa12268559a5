"""What a user looks at: training curves and sweep plots (``plots``), greedy episodes as GIFs
(``show``), the paper's Figures 5 and 6 (``figures``) and the protocol's claims table
(``report``). Imports learning, loop (episodes), storage and tasks; no phase imports a view's
internals but its drawing functions."""
