"""mic_sim.prior"""
