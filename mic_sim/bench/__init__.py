"""mic_sim.bench"""
