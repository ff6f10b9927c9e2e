"""`python -m avp_cli.zoo`: the zoo's commands (`avp_cli.studies.zoo`) under their older entry point."""

from avp_cli.studies.zoo import app

if __name__ == "__main__":
    app()
