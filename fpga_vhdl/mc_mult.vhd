-- mc_mult: an exact signed product a * b in three pipeline stages (four
-- with in_reg_g), built from 18x18 embedded multipliers (the EP2C20's and
-- the ECP5's MULT18).
--
-- No model of its own: it computes the exact product that mc_fix_mult
-- rounds (the blocks then round and saturate it in a stage of their own),
-- so a block using it is bit-true to its model with mc_mult_latency_c more
-- cycles of latency.
--
-- Each operand is cut into digits of 17 bits, unsigned, and a signed top
-- digit of at most 18 bits (a_w <= 35, b_w <= 35: at most two digits each),
-- so every digit product is one 18x18 signed multiplier:
--   stage 0: (in_reg_g) the operands registered, nothing but the multipliers
--            behind them: a placer puts them beside the multipliers (the
--            caller's register may have other loads and sit far away);
--   stage 1: the digit products, each into its register (the multiplier's
--            output register: nothing but routing before and after it);
--   stage 2: per digit j of b, the digit products of a summed (one add);
--   stage 3: the sums of the digits of b (one add) into the product register.
-- An operand of one digit skips an add, never a stage: the latency is 3
-- (4 with in_reg_g) clocks whatever the widths, one product per clock.
--
-- en marks the clocks whose operands are a product to form (the caller's
-- valid bit; default '1'): each stage loads only when the stage before it
-- holds such a product, so an idle multiplier holds its registers (clock
-- enables: an FPGA's FFs have them for free, and a simulator then does not
-- update a few hundred register bits every clock).  A product issued with
-- en = '1' is on p exactly the latency later, whatever the clocks between
-- issues; p is meaningful only then.
--
-- The sums add the upper word only: x + (y << 17) = ((y + (x >> 17)) << 17)
-- with x's low 17 bits below, exactly (fewer adder bits, in the fabric and
-- in a simulator).
--
-- Scaling and overflow: exact (p has a_w + b_w bits).

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

library work;
use work.mc_fix_pkg.all;

entity mc_mult is
  generic (
    a_w      : positive;        -- signed operand widths, at most 35 bits each
    b_w      : positive;
    in_reg_g : boolean := true  -- stage 0: operand registers (false: the caller's are)
  );
  port (
    clk : in  std_logic;
    en  : in  std_logic := '1';   -- a and b are a product to form in this clock
    a   : in  signed(a_w - 1 downto 0);
    b   : in  signed(b_w - 1 downto 0);
    p   : out signed(a_w + b_w - 1 downto 0)   -- a * b, 4 clocks later (3 without in_reg_g)
  );
end entity mc_mult;

architecture rtl of mc_mult is
  constant d_c  : natural := 17;                       -- bits of a low digit
  constant na_c : natural := (maximum(a_w, 2) - 2) / d_c + 1;
  constant nb_c : natural := (maximum(b_w, 2) - 2) / d_c + 1;
  constant pw_c : natural := a_w + b_w;

  -- digit k of x (width w): the low ones zero-extended by a sign bit, the top one signed
  function digit(x : signed; w, n, k : natural) return signed is
    variable r : signed(18 downto 0) := (others => '0');
  begin
    if n = 1 then
      r := resize(x, 19);
    elsif k = 0 then
      r := signed(resize(unsigned(x(d_c - 1 downto 0)), 19));
    else
      r := resize(x(w - 1 downto d_c), 19);
    end if;
    return r(17 downto 0);
  end function;

  type pp_t is array (0 to 3) of signed(35 downto 0);
  signal a_i      : signed(a_w - 1 downto 0);   -- the multipliers' operands
  signal b_i      : signed(b_w - 1 downto 0);
  signal v_i      : std_logic;                  -- a_i, b_i hold a product to form
  signal v_r      : std_logic_vector(1 to 2) := (others => '0');   -- pp_r, q_r hold one
  signal pp, pp_r : pp_t := (others => (others => '0'));
  signal q0, q1   : signed(pw_c - 1 downto 0);
  signal pq       : signed(pw_c - 1 downto 0);
  signal q0_r     : signed(pw_c - 1 downto 0) := (others => '0');
  signal q1_r     : signed(pw_c - 1 downto 0) := (others => '0');
  signal p_r      : signed(pw_c - 1 downto 0) := (others => '0');

  -- x + y 2**d_c in w bits (x of at least d_c bits): the low d_c bits are x's, the add is
  -- over the upper word only
  function add_hi(x, y : signed; w : natural) return signed is
    variable r : signed(w - 1 downto 0);
  begin
    r(d_c - 1 downto 0)     := x(x'low + d_c - 1 downto x'low);
    r(w - 1 downto d_c)     := mc_fix_sadd(resize(y, w - d_c), resize(shift_right(x, d_c), w - d_c));
    return r;
  end function;
begin

  assert a_w <= 2 * d_c + 1 and b_w <= 2 * d_c + 1
    report "mc_mult: operands of at most 35 bits (two digits)" severity failure;

  -- (each stage's arithmetic outside the clocked process: a simulator evaluates it
  -- only when its operands change, not at every clock)
  -- stage 0: the operands
  g_in : if in_reg_g generate
    p_in : process (clk)
    begin
      if rising_edge(clk) then
        if en = '1' then
          a_i <= a;
          b_i <= b;
        end if;
        v_i <= en;
      end if;
    end process p_in;
  end generate;
  g_no_in : if not in_reg_g generate
    a_i <= a;
    b_i <= b;
    v_i <= en;
  end generate;

  -- stage 1: the digit products (i: digit of a, j: digit of b at pp(2 j + i))
  p_pp : process (a_i, b_i)
    variable pp_v : pp_t;
  begin
    pp_v := (others => (others => '0'));
    for j in 0 to nb_c - 1 loop
      for i in 0 to na_c - 1 loop
        pp_v(2 * j + i) := mc_fix_smul(digit(a_i, a_w, na_c, i), digit(b_i, b_w, nb_c, j));
      end loop;
    end loop;
    pp <= pp_v;
  end process p_pp;

  -- stage 2: the digits of a summed, per digit of b
  g_q1 : if na_c = 1 generate
    q0 <= resize(pp_r(0), pw_c);
    q1 <= resize(pp_r(2), pw_c);
  end generate;
  g_q2 : if na_c = 2 generate
    q0 <= add_hi(pp_r(0), pp_r(1), pw_c);
    q1 <= add_hi(pp_r(2), pp_r(3), pw_c);
  end generate;

  -- stage 3: the product
  pq <= q0_r when nb_c = 1 else add_hi(q0_r, q1_r, pw_c);

  p_reg : process (clk)
  begin
    if rising_edge(clk) then
      if v_i = '1' then
        pp_r <= pp;
      end if;
      if v_r(1) = '1' then
        q0_r <= q0;
        q1_r <= q1;
      end if;
      if v_r(2) = '1' then
        p_r <= pq;
      end if;
      v_r <= v_i & v_r(1);
    end if;
  end process p_reg;

  p <= p_r;

end architecture rtl;
