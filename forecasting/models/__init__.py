"""The forecasters: the analysts' baselines, Mohler's self-exciting grid model, the ST-GCN and its training."""
