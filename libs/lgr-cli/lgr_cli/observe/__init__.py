"""The bus tools: tap, record and replay (MCAP), the Rerun view, the contact sheet. They import lgr_common only."""
