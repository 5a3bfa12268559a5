"""What a user looks at, drawn from what the phases computed: training curves and sweep plots
(``plots``), greedy episodes as GIFs (``show``), the paper's Figures 5 and 6 (``figures``). Imports
learning, loop (episodes), storage and tasks; never a phase."""
