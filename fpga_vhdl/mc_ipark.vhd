-- mc_ipark: rotor-frame voltage references to the stationary frame.
--
-- Bit-true twin of firmware_model/fpga/mc_ipark.py (class mc_ipark), which
-- documents the arithmetic and its error bound; the benches prove the two
-- equal (cocotb_tests/test_mc_ipark.py).
--
--   v_alpha = v_d cos - v_q sin
--   v_beta  = v_q cos + v_d sin
--
-- The arithmetic and timing are mc_park_ipark's inverse Park (four exact products,
-- one HALF_UP rounding per output to mc_fmt_v_alpha_beta_c, SAT; latency 4 cycles, one
-- vector per clock), with its inverse input tied high; this entity gives it its ports.

library ieee;
use ieee.std_logic_1164.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;

entity mc_ipark is
  port (
    clk       : in  std_logic;
    rst       : in  std_logic;   -- synchronous, active high
    in_valid  : in  std_logic;
    v_d       : in  std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0);
    v_q       : in  std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0);
    sin       : in  std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0);
    cos       : in  std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0);
    out_valid : out std_logic;
    v_alpha   : out std_logic_vector(mc_fix_width(mc_fmt_v_alpha_beta_c) - 1 downto 0);
    v_beta    : out std_logic_vector(mc_fix_width(mc_fmt_v_alpha_beta_c) - 1 downto 0)
  );
end entity mc_ipark;

architecture rtl of mc_ipark is
begin

  u_rot : entity work.mc_park_ipark
    port map (clk => clk, rst => rst, in_valid => in_valid, inverse => '1', i_alpha => (others => '0'),
              i_beta => (others => '0'), v_d => v_d, v_q => v_q, sin => sin, cos => cos,
              out_valid_p => open, i_d => open, i_q => open, out_valid_i => out_valid, v_alpha => v_alpha,
              v_beta => v_beta);

end architecture rtl;
