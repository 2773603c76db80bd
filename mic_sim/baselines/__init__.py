"""mic_sim.baselines"""
