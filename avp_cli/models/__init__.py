"""The trained sensor models: the scaled-mixture likelihood table and its checked file (`likelihood`), the EM
fit and scaling of one likelihood (`fitting`), calibration figures (`calibration`), the likelihood figures
(`plots`). Imports `core` and `io` only (and `avp_cli.errors`); knows no trials or CLI."""
