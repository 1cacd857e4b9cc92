"""Central IVHM: receding-horizon GLS fault estimation (paper eq. 3.24-3.27) and alerts."""
